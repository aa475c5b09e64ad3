"""Scenario configuration: the thesis's Section 5.5 run, as data.

The default file is ``aiauv_gym/configs/thesis_scenario.json`` (see its ``_doc``);
``thesis-literal`` (``aiauv_gym/configs/thesis_literal.json``) is the same scenario
with every number of the thesis taken literally. :class:`ScenarioConfig` reads a
file or a packaged name, checks every key before anything runs and turns it into a
set-point schedule.

Every key is checked for its type and range; an unknown key, a missing key, a
string where a number belongs, a boolean where a number belongs, a non-finite or
non-positive duration, a run of more than :data:`MAX_STEPS` control steps (unless
``allow_long=True``), a top-level value that is not a JSON object and a nested
object with a missing or unknown key all raise :class:`ConfigurationError` naming
the key (``scenario config 'x.json': key 'obstacles[0].center' ...``). Keys that
start with ``_`` are comments. A file may start from a packaged config with
``"extends": "thesis"`` and override keys of it.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from aiauv_gym.control.conditioning import CONDITIONINGS
from aiauv_gym.control.controller import PRESERVE_MODES, THESIS_TASK_NAMES, ThesisGains
from aiauv_gym.control.decoupled import ALLOCATIONS, PROJECTIONS, WEIGHTINGS
from aiauv_gym.control.hierarchy import CARRY_BARRIERS
from aiauv_gym.control.tasks.base import NORMALIZATIONS
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.integrators import INTEGRATORS
from aiauv_gym.model.rotations import rot_to_quat

#: Packaged configurations, by the name ``--config`` accepts.
PACKAGED: dict[str, str] = {
    "thesis": "thesis_scenario.json",
    "thesis-literal": "thesis_literal.json",
}

#: Most control steps a run may have without ``allow_long=True`` (``--allow-long``):
#: 25 times the packaged scenario's 8000.
MAX_STEPS = 200_000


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


# ----------------------------------------------------------------- value checks
class _Checker:
    """Checks of one config source; every message names the source and the key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, what: str, value: object) -> ConfigurationError:
        """The error for ``key``: it ``what``, but got ``value``."""
        shown = repr(value) if not isinstance(value, dict | list) else type(value).__name__
        return ConfigurationError(
            f"scenario config {self.source}: key {key!r} {what}, got {shown} "
            f"({type(value).__name__})"
        )

    def number(
        self, key: str, value: object, *, low: float = -math.inf, strict: bool = False
    ) -> float:
        """A finite real number (not a bool, not a string) > low (strict) or >= low."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, "must be a number", value)
        v = float(value)
        if not math.isfinite(v):
            raise self.fail(key, "must be finite", value)
        if (strict and not v > low) or (not strict and not v >= low):
            bound = f"> {low:g}" if strict else f">= {low:g}"
            raise self.fail(key, f"must be {bound}", value)
        return v

    def positive(self, key: str, value: object) -> float:
        """A positive finite number."""
        return self.number(key, value, low=0.0, strict=True)

    def nonneg(self, key: str, value: object) -> float:
        """A finite number >= 0."""
        return self.number(key, value, low=0.0)

    def vector(
        self, key: str, value: object, size: int | None = None, positive: bool = False
    ) -> list[float]:
        """A list of finite numbers (of ``size`` entries; each > 0 if ``positive``)."""
        if not isinstance(value, list):
            raise self.fail(key, "must be a list of numbers", value)
        if size is not None and len(value) != size:
            raise self.fail(key, f"must have {size} entries (has {len(value)})", value)
        check = self.positive if positive else self.number
        return [check(f"{key}[{i}]", v) for i, v in enumerate(value)]

    def choice(self, key: str, value: object, options: tuple[str, ...]) -> str:
        """One of ``options``."""
        if not isinstance(value, str) or value not in options:
            raise self.fail(key, f"must be one of {list(options)}", value)
        return value

    def flag(self, key: str, value: object) -> bool:
        """A JSON boolean."""
        if not isinstance(value, bool):
            raise self.fail(key, "must be true or false", value)
        return value

    def obj(
        self,
        key: str,
        value: object,
        required: tuple[str, ...],
        optional: tuple[str, ...] = (),
    ) -> dict[str, Any]:
        """A JSON object with exactly the ``required`` keys (and maybe ``optional`` ones)."""
        if not isinstance(value, dict):
            raise self.fail(key, "must be a JSON object", value)
        data = {k: v for k, v in value.items() if not str(k).startswith("_")}
        missing = [k for k in required if k not in data]
        if missing:
            raise ConfigurationError(
                f"scenario config {self.source}: key {key!r} misses "
                f"{', '.join(repr(f'{key}.{k}') for k in missing)}"
            )
        self.unknown(key, data, required + optional)
        return data

    def unknown(self, where: str, data: dict, known: tuple[str, ...]) -> None:
        """Raise for the first key of ``data`` not in ``known`` (with a suggestion)."""
        for k in data:
            if k not in known:
                near = difflib.get_close_matches(str(k), known, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                prefix = f"{where}." if where else ""
                raise ConfigurationError(
                    f"scenario config {self.source}: unknown key {prefix}{k!r}{hint} "
                    f"(known: {', '.join(sorted(known))})"
                )


def _initial_state(c: _Checker, key: str, value: object) -> dict[str, list[float]]:
    d = c.obj(key, value, ("p", "q", "theta"))
    q = c.vector(f"{key}.q", d["q"], 4)
    if math.sqrt(sum(v * v for v in q)) < 1e-9:
        raise c.fail(f"{key}.q", "must be a nonzero quaternion", q)
    theta = c.vector(f"{key}.theta", d["theta"])
    if not theta:
        raise c.fail(f"{key}.theta", "must list the joint angles", theta)
    return {"p": c.vector(f"{key}.p", d["p"], 3), "q": q, "theta": theta}


def _obstacles(c: _Checker, key: str, value: object) -> list[dict[str, Any]]:
    if not isinstance(value, list):
        raise c.fail(key, "must be a list of {center, radius} objects", value)
    out = []
    for i, item in enumerate(value):
        d = c.obj(f"{key}[{i}]", item, ("center", "radius"))
        out.append(
            {
                "center": c.vector(f"{key}[{i}].center", d["center"], 3),
                "radius": c.positive(f"{key}[{i}].radius", d["radius"]),
            }
        )
    return out


def _reference(c: _Checker, key: str, value: object) -> dict[str, float]:
    d = c.obj(key, value, ("damping", "natural_frequency"))
    return {
        "damping": c.positive(f"{key}.damping", d["damping"]),
        "natural_frequency": c.positive(f"{key}.natural_frequency", d["natural_frequency"]),
    }


def _segments(c: _Checker, key: str, value: object) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not value:
        raise c.fail(key, "must be a non-empty list of segment objects", value)
    out = []
    for i, item in enumerate(value):
        where = f"{key}[{i}]"
        if not isinstance(item, dict):
            raise c.fail(where, "must be a JSON object", item)
        has_witness = "witness_theta" in item
        if has_witness == ("position" in item):
            raise ConfigurationError(
                f"scenario config {c.source}: {where} needs exactly one of "
                f"'witness_theta' (a reachable pose) and 'position' (with "
                f"'attitude_from_segment')"
            )
        if has_witness:
            d = c.obj(where, item, ("start", "witness_theta", "reachable"))
            seg = {"witness_theta": c.vector(f"{where}.witness_theta", d["witness_theta"])}
        else:
            d = c.obj(where, item, ("start", "position", "attitude_from_segment", "reachable"))
            ref = d["attitude_from_segment"]
            if isinstance(ref, bool) or not isinstance(ref, int) or not 0 <= ref < i:
                raise c.fail(
                    f"{where}.attitude_from_segment",
                    f"must be the index of an earlier segment (0..{i - 1})",
                    ref,
                )
            seg = {
                "position": c.vector(f"{where}.position", d["position"], 3),
                "attitude_from_segment": ref,
            }
        seg["start"] = c.nonneg(f"{where}.start", d["start"])
        seg["reachable"] = c.flag(f"{where}.reachable", d["reachable"])
        out.append(seg)
    starts = [s["start"] for s in out]
    if starts[0] != 0.0 or any(b <= a for a, b in zip(starts, starts[1:], strict=False)):
        raise c.fail(key, "must have start times that begin at 0 and increase", starts)
    return out


def _base_setpoint(c: _Checker, key: str, value: object) -> str | list[float]:
    if isinstance(value, str):
        if value != "initial":
            raise c.fail(key, 'must be "initial" or a list of 3 numbers [m]', value)
        return value
    return c.vector(key, value, 3)


def _posture(c: _Checker, key: str, value: object) -> dict[str, float] | None:
    if value is None:
        return None
    d = c.obj(key, value, ("epsilon", "weight"))
    return {
        "epsilon": c.positive(f"{key}.epsilon", d["epsilon"]),
        "weight": c.positive(f"{key}.weight", d["weight"]),
    }


def _normalization(c: _Checker, key: str, value: object) -> str | dict[str, str]:
    if isinstance(value, dict):
        d = c.obj(key, value, THESIS_TASK_NAMES)
        return {k: c.choice(f"{key}.{k}", d[k], NORMALIZATIONS) for k in THESIS_TASK_NAMES}
    return c.choice(key, value, NORMALIZATIONS)


def _kappa(c: _Checker, key: str, value: object) -> float:
    v = c.positive(key, value)
    if not v < 1.0:
        raise c.fail(key, "must be in (0, 1)", value)
    return v


#: Options of the decoupled baseline (``"decoupled"`` key) -> check name or choices.
_DECOUPLED: dict[str, str | tuple[str, ...]] = {
    "velocity_gain": "positive",
    "default_task_gain": "positive",
    "set_gain": "positive",
    "set_activation": "nonneg",
    "damping": "nonneg",
    "allocation_regularization": "nonneg",
    "feedforward": "flag",
    "projection": PROJECTIONS,
    "allocation": ALLOCATIONS,
    "allocation_weighting": WEIGHTINGS,
}


def _decoupled(c: _Checker, key: str, value: object) -> dict[str, Any] | None:
    """Keyword arguments of :class:`~aiauv_gym.control.decoupled.DecoupledController`."""
    if value is None:
        return None
    d = c.obj(key, value, (), tuple(_DECOUPLED))
    out: dict[str, Any] = {}
    for k, v in d.items():
        check = _DECOUPLED[k]
        if isinstance(check, tuple):
            out[k] = c.choice(f"{key}.{k}", v, check)
        else:
            out[k] = getattr(c, check)(f"{key}.{k}", v)
    return out


_Check = Callable[[_Checker, str, object], Any]

#: Key -> check; the keys with a default in :class:`ScenarioConfig` may be left out.
_SCHEMA: dict[str, _Check] = {
    "duration": lambda c, k, v: c.positive(k, v),
    "control_period": lambda c, k, v: c.positive(k, v),
    "du_max": lambda c, k, v: c.positive(k, v),
    "u_max": lambda c, k, v: c.positive(k, v),
    "integrator": lambda c, k, v: c.choice(k, v, INTEGRATORS),
    "max_substep": lambda c, k, v: c.positive(k, v),
    "initial_state": _initial_state,
    "obstacles": _obstacles,
    "obstacle_margin": lambda c, k, v: c.nonneg(k, v),
    "sigma_min": lambda c, k, v: c.positive(k, v),
    "epsilon": lambda c, k, v: c.vector(k, v, 4, positive=True),
    "weights": lambda c, k, v: c.vector(k, v, 4, positive=True),
    "ecbf_gains": lambda c, k, v: c.vector(k, v, 2, positive=True),
    "reference": _reference,
    "segments": _segments,
    "base_setpoint": _base_setpoint,
    "rate_penalty": lambda c, k, v: c.nonneg(k, v),
    "barrier_tightening": lambda c, k, v: c.nonneg(k, v),
    "clf_normalization": _normalization,
    "clf_value_offset": lambda c, k, v: c.positive(k, v),
    "preserve": lambda c, k, v: c.choice(k, v, PRESERVE_MODES),
    "output_tol": lambda c, k, v: c.nonneg(k, v),
    "carry_barriers": lambda c, k, v: c.choice(k, v, CARRY_BARRIERS),
    "conditioning": lambda c, k, v: c.choice(k, v, CONDITIONINGS),
    "conditioning_kappa": _kappa,
    "condition_levels": lambda c, k, v: c.choice(k, v, ("last", "all")),
    "posture": _posture,
    "decoupled": _decoupled,
}


@dataclass
class ScenarioConfig:
    """The scenario's numbers (units: s, m, rad, N). Build with :meth:`load`.

    The keys and their meaning are documented in the packaged file's ``_doc`` and
    in ``docs/controller.md``; the defaults below are those of the packaged
    ``thesis`` config where a file leaves a key out.
    """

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
    clf_normalization: str | dict[str, str] = "sqrt"
    clf_value_offset: float = 1e-6
    preserve: str = "outputs"
    output_tol: float = 1e-4
    carry_barriers: str = "bound"
    conditioning: str = "floor"
    conditioning_kappa: float = 1e-4
    condition_levels: str = "last"
    posture: dict[str, float] | None = None
    decoupled: dict[str, Any] | None = None
    source: str = "<dict>"
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(
        cls, path: str | Path | None = None, *, allow_long: bool = False, **overrides: Any
    ) -> ScenarioConfig:
        """Read a config, apply ``overrides`` (same keys) and check everything.

        Args:
            path: A JSON file, a packaged name (:data:`PACKAGED`: ``"thesis"``,
                ``"thesis-literal"``) or None for ``"thesis"``.
            allow_long: Accept more than :data:`MAX_STEPS` control steps.
            **overrides: Keys that replace those of the file.

        Raises:
            ConfigurationError: For a missing or unreadable file, bad JSON or any bad
                key (the message names it).
        """
        data, source = _read(path)
        return cls.from_dict({**data, **overrides}, source=source, allow_long=allow_long)

    @classmethod
    def from_dict(
        cls, data: object, *, source: str = "<dict>", allow_long: bool = False
    ) -> ScenarioConfig:
        """Check a config given as a dict (see :meth:`load`)."""
        c = _Checker(source)
        if not isinstance(data, dict):
            raise ConfigurationError(
                f"scenario config {source}: the top level must be a JSON object of keys, "
                f"got a {type(data).__name__}"
            )
        data = {k: v for k, v in data.items() if not str(k).startswith("_")}
        c.unknown("", data, tuple(_SCHEMA))
        required = [f.name for f in fields(cls) if f.name in _SCHEMA and f.default is MISSING]
        missing = [k for k in required if k not in data]
        if missing:
            raise ConfigurationError(f"scenario config {source}: missing keys {missing}")
        values = {k: _SCHEMA[k](c, k, v) for k, v in data.items()}
        cfg = cls(**values, source=source)
        cfg.validate(allow_long=allow_long)
        return cfg

    def validate(self, allow_long: bool = False) -> None:
        """Raise :class:`ConfigurationError` for numbers that are fine alone but not together."""
        src = f"scenario config {self.source}"
        steps = self.duration / self.control_period
        if steps < 1.0 - 1e-9:
            raise ConfigurationError(
                f"{src}: key 'duration' ({self.duration:g} s) is shorter than one control "
                f"period ('control_period' {self.control_period:g} s)"
            )
        if steps > MAX_STEPS and not allow_long:
            raise ConfigurationError(
                f"{src}: 'duration' / 'control_period' = {steps:.3g} control steps, more than "
                f"{MAX_STEPS}; pass allow_long=True (--allow-long) if that is meant"
            )
        if self.max_substep > self.control_period:
            raise ConfigurationError(
                f"{src}: key 'max_substep' ({self.max_substep:g} s) must not exceed "
                f"'control_period' ({self.control_period:g} s)"
            )
        n = len(self.initial_state["theta"])
        for i, seg in enumerate(self.segments):
            if "witness_theta" in seg and len(seg["witness_theta"]) != n:
                raise ConfigurationError(
                    f"{src}: key 'segments[{i}].witness_theta' has {len(seg['witness_theta'])} "
                    f"joint angles, 'initial_state.theta' has {n}"
                )

    def check_model(self, model: AIAUV) -> None:
        """Raise :class:`ConfigurationError` if the config does not fit ``model``."""
        n = len(self.initial_state["theta"])
        if n != model.n_joints:
            raise ConfigurationError(
                f"scenario config {self.source}: key 'initial_state.theta' has {n} joint "
                f"angles, the vehicle has {model.n_joints} joints"
            )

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
            clf_value_offset=self.clf_value_offset,
            posture_epsilon=None if self.posture is None else self.posture["epsilon"],
            posture_weight=1.0 if self.posture is None else self.posture["weight"],
        )

    @property
    def obstacle_list(self) -> list[tuple[np.ndarray, float]]:
        """Obstacles as ``(centre [m], radius [m])``."""
        return [(np.asarray(o["center"], dtype=float), float(o["radius"])) for o in self.obstacles]

    @property
    def n_steps(self) -> int:
        """Number of control steps."""
        return max(1, int(round(self.duration / self.control_period)))

    def initial_vector(self, model: AIAUV) -> np.ndarray:
        """The initial state vector (zero velocity)."""
        self.check_model(model)
        s = self.initial_state
        return model.initial_state(p=s["p"], q=s["q"], theta=s["theta"])

    def base_target(self, model: AIAUV) -> np.ndarray:
        """Base position set-point [m] (``"initial"``: where the base starts)."""
        if isinstance(self.base_setpoint, str):
            return np.asarray(self.initial_state["p"], dtype=float)
        return np.asarray(self.base_setpoint, dtype=float)

    def setpoints(self, model: AIAUV) -> list[SetPoint]:
        """The end-effector schedule; witness set-points by forward kinematics."""
        self.check_model(model)
        q0 = np.asarray(self.initial_state["q"], dtype=float)
        base = np.concatenate([self.initial_state["p"], q0 / np.linalg.norm(q0)])
        out: list[SetPoint] = []
        for seg in self.segments:
            if "witness_theta" in seg:
                pose = model.end_effector_pose(np.concatenate([base, seg["witness_theta"]]))
                pos, quat = pose[:3, 3], rot_to_quat(pose[:3, :3])
            else:
                ref = int(seg["attitude_from_segment"])
                pos, quat = np.asarray(seg["position"], dtype=float), out[ref].quaternion
            out.append(SetPoint(float(seg["start"]), pos, quat, bool(seg["reachable"])))
        return out

    def segment_end(self, index: int) -> float:
        """End time [s] of segment ``index`` (the next start, or the duration)."""
        if index + 1 < len(self.segments):
            return float(self.segments[index + 1]["start"])
        return float(self.duration)


def _read(path: str | Path | None) -> tuple[dict[str, Any], str]:
    """Return the raw dict of a config (``extends`` resolved) and its source label."""
    if path is None:
        path = "thesis"
    name = str(path)
    if name in PACKAGED:
        text = resources.files("aiauv_gym.configs").joinpath(PACKAGED[name]).read_text()
        source, base_dir = repr(name), None
    else:
        file = Path(path)
        if not file.is_file():
            raise ConfigurationError(
                f"scenario config {name!r}: no such file (packaged configs: {', '.join(PACKAGED)})"
            )
        text, source, base_dir = file.read_text(), repr(str(file)), file.parent
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigurationError(f"scenario config {source}: not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigurationError(
            f"scenario config {source}: the top level must be a JSON object of keys, "
            f"got a {type(data).__name__}"
        )
    parent = data.pop("extends", None)
    if parent is not None:
        if not isinstance(parent, str):
            raise ConfigurationError(
                f"scenario config {source}: key 'extends' must name a packaged config or a "
                f"file, got {parent!r}"
            )
        if parent not in PACKAGED and base_dir is not None:
            parent = str(base_dir / parent)
        base, _ = _read(parent)
        data = {**{k: v for k, v in base.items() if not k.startswith("_")}, **data}
    return data, source


def active_setpoint(setpoints: list[SetPoint], t: float) -> int:
    """Index of the set-point active at time t [s]."""
    idx = 0
    for i, sp in enumerate(setpoints):
        if t + 1e-9 >= sp.start:
            idx = i
    return idx
