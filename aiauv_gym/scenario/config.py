"""Scenario configuration: the thesis's Section 5.5 run, as data.

The default file is ``aiauv_gym/configs/thesis_scenario.json`` (see its ``_doc``).
:class:`ScenarioConfig` validates it and turns it into a set-point schedule.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from aiauv_gym.control.controller import PRESERVE_MODES, ThesisGains
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.rotations import rot_to_quat


class SetPoint(NamedTuple):
    """One end-effector set-point of the schedule.

    Attributes:
        start: Time it becomes active [s].
        position: Desired end-effector position, world frame [m]. Shape (3,).
        quaternion: Desired end-effector attitude (scalar first). Shape (4,).
        reachable: Whether it can be reached with the base held and every barrier
            respected (False for the one inside the obstacle and the one out of reach).
    """

    start: float
    position: np.ndarray
    quaternion: np.ndarray
    reachable: bool


@dataclass
class ScenarioConfig:
    """The scenario's numbers (units: s, m, rad, N). Build with :meth:`load`."""

    duration: float
    control_period: float
    du_max: float
    u_max: float
    integrator: str
    max_substep: float
    initial_state: dict[str, list[float]]
    obstacles: list[dict[str, Any]]
    obstacle_margin: float
    sigma_min: float
    epsilon: list[float]
    weights: list[float]
    ecbf_gains: list[float]
    reference: dict[str, float]
    segments: list[dict[str, Any]]
    base_setpoint: str | list[float] = "initial"
    rate_penalty: float = 0.0
    barrier_tightening: float = 0.0
    clf_normalization: str = "sqrt"
    preserve: str = "outputs"
    output_tol: float = 1e-4
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: Any) -> ScenarioConfig:
        """Read a JSON config (default: the packaged thesis scenario), then apply overrides."""
        if path is None:
            text = resources.files("aiauv_gym.configs").joinpath("thesis_scenario.json").read_text()
        else:
            text = Path(path).read_text()
        data = {k: v for k, v in json.loads(text).items() if not k.startswith("_")}
        data.update(overrides)
        known = set(cls.__dataclass_fields__) - {"extra"}
        extra = {k: data.pop(k) for k in list(data) if k not in known}
        missing = (
            known
            - set(data)
            - {
                "base_setpoint",
                "rate_penalty",
                "barrier_tightening",
                "clf_normalization",
                "preserve",
                "output_tol",
            }
        )
        if missing:
            raise ConfigurationError(f"scenario config misses keys {sorted(missing)}")
        cfg = cls(**data, extra=extra)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        """Raise :class:`ConfigurationError` for inconsistent numbers."""
        if not (self.duration > 0 and self.control_period > 0 and self.du_max > 0):
            raise ConfigurationError("duration, control_period and du_max must be positive")
        starts = [s["start"] for s in self.segments]
        if (
            not starts
            or starts[0] != 0.0
            or any(b <= a for a, b in zip(starts, starts[1:], strict=False))
        ):
            raise ConfigurationError(f"segment starts must begin at 0 and increase, got {starts}")
        for s in self.segments:
            if ("witness_theta" in s) == ("position" in s):
                raise ConfigurationError(
                    f"segment {s} needs exactly one of witness_theta, position"
                )
        if self.preserve not in PRESERVE_MODES:
            raise ConfigurationError(
                f"preserve must be one of {PRESERVE_MODES}, got {self.preserve!r}"
            )
        if len(self.epsilon) != 4 or len(self.weights) != 4 or len(self.ecbf_gains) != 2:
            raise ConfigurationError("epsilon and weights need 4 entries, ecbf_gains 2")

    @property
    def gains(self) -> ThesisGains:
        """The controller parameters as :class:`ThesisGains`."""
        return ThesisGains(
            epsilon=tuple(self.epsilon),
            weights=tuple(self.weights),
            ecbf_gains=tuple(self.ecbf_gains),
            sigma_min=self.sigma_min,
            obstacle_margin=self.obstacle_margin,
            tightening=self.barrier_tightening,
            clf_normalization=self.clf_normalization,
        )

    @property
    def obstacle_list(self) -> list[tuple[np.ndarray, float]]:
        """Obstacles as ``(centre [m], radius [m])``."""
        return [(np.asarray(o["center"], dtype=float), float(o["radius"])) for o in self.obstacles]

    @property
    def n_steps(self) -> int:
        """Number of control steps."""
        return int(round(self.duration / self.control_period))

    def initial_vector(self, model: AIAUV) -> np.ndarray:
        """The initial state vector (zero velocity)."""
        s = self.initial_state
        return model.initial_state(p=s["p"], q=s["q"], theta=s["theta"])

    def base_target(self, model: AIAUV) -> np.ndarray:
        """Base position set-point [m] (``"initial"``: where the base starts)."""
        if isinstance(self.base_setpoint, str):
            return np.asarray(self.initial_state["p"], dtype=float)
        return np.asarray(self.base_setpoint, dtype=float)

    def setpoints(self, model: AIAUV) -> list[SetPoint]:
        """The end-effector schedule; witness set-points by forward kinematics."""
        base = np.concatenate([self.initial_state["p"], self.initial_state["q"]])
        out: list[SetPoint] = []
        for seg in self.segments:
            if "witness_theta" in seg:
                pose = model.end_effector_pose(np.concatenate([base, seg["witness_theta"]]))
                pos, quat = pose[:3, 3], rot_to_quat(pose[:3, :3])
            else:
                ref = int(seg["attitude_from_segment"])
                if ref >= len(out):
                    raise ConfigurationError("attitude_from_segment must name an earlier segment")
                pos, quat = np.asarray(seg["position"], dtype=float), out[ref].quaternion
            out.append(SetPoint(float(seg["start"]), pos, quat, bool(seg["reachable"])))
        return out


def active_setpoint(setpoints: list[SetPoint], t: float) -> int:
    """Index of the set-point active at time t [s]."""
    idx = 0
    for i, sp in enumerate(setpoints):
        if t + 1e-9 >= sp.start:
            idx = i
    return idx
