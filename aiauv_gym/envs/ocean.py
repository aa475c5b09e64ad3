"""What the nominal model does not know: current, plant mismatch, sensor noise, randomisation.

An AIAUV env keeps ``env.model`` as the *nominal* model (the one the safety filter
and the reference controller use, and the one barrier values and rewards are measured
with) and steps a *plant* ``env.plant``. :class:`OceanConditions` owns the plant, the
ocean current, the observation noise and the per-episode domain randomisation. With
none of them switched on, the plant is the nominal model itself (the very same
object) and nothing else changes: observations, infos and the random streams are
those of an env without this module.

* **Current** (``current=``): a 3-vector [m/s] (NWU world frame, constant) or a
  :class:`~aiauv_gym.model.current.CurrentModel` (e.g. the Gauss-Markov
  :class:`~aiauv_gym.model.current.GaussMarkovCurrent`), held constant over each
  control step and advanced between steps.
* **Plant parameters** (``plant_params=``): the plant's
  :class:`~aiauv_gym.model.VehicleParams` (e.g. ``VehicleParams.eelume().perturbed(
  mass=1.2, thruster_gains=0.9, failed_thrusters=[3])``); same geometry as the nominal
  vehicle (link lengths, joint axes, thruster count), anything else may differ.
* **Sensor noise** (``observation_noise=``): :class:`ObservationNoise`, acting on the
  *state* as the vehicle's sensors measure it (std and bias per state entry, a delay
  in steps, optional extra white noise per observation block), or its std alone (a
  scalar, a (29,) array or a dict by block of :func:`state_structure`). The env
  computes the observation from the estimated state with its normal observation
  code, so every derived entry is consistent with the estimate.
* **Randomisation** (``randomization=``): :class:`DomainRandomization`, a name of
  :data:`RANDOMIZATIONS` (``"ocean"``, ``"ocean:eval"``, ``"current"``, ...), a dict or
  a JSON file; it draws the current, the plant mismatch and the noise level at every
  reset, from the train or the eval ranges.

Random draws (noise, current, randomisation) use a generator of their own, seeded
from the env's reset seed, so the episodes a seed gives (start, target, obstacle) are
the same with and without these disturbances.
"""

from __future__ import annotations

import copy
import json
import math
from collections import deque
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model.current import (
    ConstantCurrent,
    CurrentModel,
    GaussMarkovCurrent,
    as_current_model,
)

FEEDBACK_MODES = ("true", "estimated")
"""What the filter and controllers may be told to use: the true or the noisy state."""

_SEED_KEY = 11  # spawn key of the disturbance generator (independent of env.np_random)


# ----------------------------------------------------------------- noise
def state_structure(n_joints: int) -> dict[str, int]:
    """Blocks of the state x (layout of :mod:`aiauv_gym.model.vehicle`) and their lengths.

    ``base_position`` [m, NWU world], ``base_quaternion`` (eta, eps), ``joint_angles``
    [rad], ``base_linear_velocity`` [m/s, base frame], ``base_angular_velocity``
    [rad/s, base frame], ``joint_velocities`` [rad/s]; 13 + 2 n entries in all.
    """
    return {
        "base_position": 3,
        "base_quaternion": 4,
        "joint_angles": n_joints,
        "base_linear_velocity": 3,
        "base_angular_velocity": 3,
        "joint_velocities": n_joints,
    }


def _per_entry(value: Any, structure: dict[str, int], name: str, kind: str) -> np.ndarray:
    """A scalar, a full-length array or a ``{block: value}`` dict as one value per entry."""
    size = sum(structure.values())
    if isinstance(value, dict):
        unknown = set(value) - set(structure)
        if unknown:
            raise ConfigurationError(
                f"{name}: unknown {kind} blocks {sorted(unknown)}; use {list(structure)}"
            )
        parts = []
        for block, n in structure.items():
            v = np.asarray(value.get(block, 0.0), dtype=np.float64)
            if v.shape not in ((), (n,)):
                raise ConfigurationError(f"{name}[{block!r}] must be a scalar or shape ({n},)")
            parts.append(np.broadcast_to(v, (n,)))
        out = np.concatenate(parts)
    else:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape not in ((), (size,)):
            raise ConfigurationError(
                f"{name} must be a scalar, shape ({size},) or a dict by {kind} block, "
                f"got {arr.shape}"
            )
        out = np.array(np.broadcast_to(arr, (size,)))
    if not np.all(np.isfinite(out)):
        raise ConfigurationError(f"{name} has NaN or infinite entries")
    return out


@dataclass(frozen=True)
class ObservationNoise:
    """Noise, bias and delay of the sensed state, from which the observation is computed.

    Sensors measure the state: at every step the env forms the estimate
    ``x_hat_k = x_{k-delay} + bias + std * n_k``, n_k ~ N(0, I) drawn per step, with
    the quaternion renormalised (where it has noise or bias); before ``delay`` steps
    have passed the reset state stands in. The observation is the env's observation
    at ``x_hat`` (gravity direction, end-effector errors, obstacle position, base
    position error and barrier values all from the estimate; the previous input is
    known exactly), plus ``observation_std * m_k`` (m_k ~ N(0, I), not delayed) if
    given, then clipped to the observation space. ``x_hat`` is the env's
    ``estimated_state``.

    Attributes:
        std: Standard deviation per state entry, in the entry's unit (a scalar for
            all, a (29,) array, or a dict ``{block: scalar or array}`` of
            :func:`state_structure`, absent blocks exact).
        bias: Constant offset per state entry, same forms as ``std``.
        delay: Delay of the sensed state [control steps], >= 0.
        observation_std: Extra white noise per observation entry (a scalar, a (70,)
            array or a dict by block of the env's ``observation_structure``), e.g.
            an obstacle sonar's on ``obstacle_relative_position``; 0 (default) for
            none. It does not enter ``estimated_state``.
    """

    std: Any = 0.0
    bias: Any = 0.0
    delay: int = 0
    observation_std: Any = 0.0

    def arrays(self, structure: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
        """``(std, bias)``, one entry per state entry of ``structure`` (:func:`state_structure`).

        Raises:
            ConfigurationError: For negative std, bad shapes, unknown blocks or delay < 0.
        """
        std = _per_entry(self.std, structure, "observation noise std", "state")
        if np.any(std < 0):
            raise ConfigurationError("observation noise std must be >= 0")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ConfigurationError(f"observation delay must be an integer >= 0, got {self.delay}")
        return std, _per_entry(self.bias, structure, "observation noise bias", "state")

    def observation_arrays(self, structure: dict[str, int]) -> np.ndarray | None:
        """``observation_std`` per entry of the env's ``observation_structure``; ``None`` if 0.

        Raises:
            ConfigurationError: For negative values, bad shapes or unknown blocks.
        """
        std = _per_entry(self.observation_std, structure, "observation_std", "observation")
        if np.any(std < 0):
            raise ConfigurationError("observation_std must be >= 0")
        return std if np.any(std > 0) else None

    @classmethod
    def parse(cls, value: Any) -> ObservationNoise | None:
        """``None``, an :class:`ObservationNoise`, a dict of its fields, or a std alone."""
        if value is None or isinstance(value, ObservationNoise):
            return value
        if isinstance(value, dict) and value and set(value) <= {f.name for f in fields(cls)}:
            return cls(**value)
        return cls(std=value)


DEFAULT_SENSOR_NOISE = ObservationNoise(
    std={
        "base_position": 0.02,
        "base_quaternion": 0.002,
        "joint_angles": 0.001,
        "base_linear_velocity": 0.01,
        "base_angular_velocity": 0.002,
        "joint_velocities": 0.005,
    }
)
"""Noise level 1 of the randomisation's ``noise_scale``, std per state block: orders of
magnitude of an acoustic/inertial navigation fix (2 cm, 0.002 on the quaternion,
about 0.2 deg), joint encoders (1 mrad), a DVL (1 cm/s), a gyro (0.002 rad/s) and
differentiated encoders (0.005 rad/s); not from a data sheet. The observation's
derived entries follow from the estimate; the previous input is known exactly."""


# ---------------------------------------------------------- randomisation
def _intervals(value: Any, name: str) -> tuple[tuple[float, float], ...]:
    """``(lo, hi)`` or a list of such pairs (their union) as a tuple of intervals."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (2,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ConfigurationError(f"{name} must be (lo, hi) or a list of (lo, hi), got {value!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr[:, 0] > arr[:, 1]):
        raise ConfigurationError(f"{name} needs finite intervals with lo <= hi, got {value!r}")
    return tuple((float(a), float(b)) for a, b in arr)


def _draw(intervals: tuple[tuple[float, float], ...], rng: np.random.Generator) -> float:
    """Uniform on a union of intervals (each chosen in proportion to its length)."""
    if len(intervals) == 1:
        return float(rng.uniform(*intervals[0]))
    lengths = np.array([b - a for a, b in intervals])
    if lengths.sum() == 0:
        return intervals[int(rng.integers(len(intervals)))][0]
    k = int(rng.choice(len(intervals), p=lengths / lengths.sum()))
    return float(rng.uniform(*intervals[k]))


@dataclass(frozen=True)
class RandomizationRanges:
    """Ranges one split of a :class:`DomainRandomization` draws from, once per episode.

    Every range is ``(lo, hi)`` or a list of ``(lo, hi)`` intervals (uniform on their
    union, so an eval split can be disjoint from the train split).

    Attributes:
        current_speed: Current speed [m/s].
        current_direction: Horizontal direction [rad] about z (up) from north (x).
        current_elevation: Elevation above the horizontal plane [rad].
        current_speed_std: Stationary std of a Gauss-Markov speed about the drawn
            speed [m/s]; 0 with ``current_direction_std`` 0 gives a constant current.
        current_direction_std: Stationary std of the Gauss-Markov direction [rad].
        current_time_constant: Correlation time of the Gauss-Markov current [s].
        mass: Factor on every link mass (neutral buoyancy kept, so inertia mismatch).
        added_mass: Factor on the added-mass coefficient.
        damping: Factor on the damping coefficients.
        thruster_gain: Factor on each thruster's thrust, drawn per thruster.
        thruster_failure_probability: Chance per episode that one thruster, drawn
            uniformly, produces no thrust.
        noise_scale: Factor on the base noise std and ``observation_std`` (the
            env's ``observation_noise``, or :data:`DEFAULT_SENSOR_NOISE`); the bias
            and delay are kept.
    """

    current_speed: Any = (0.0, 0.0)
    current_direction: Any = (-math.pi, math.pi)
    current_elevation: Any = (0.0, 0.0)
    current_speed_std: float = 0.0
    current_direction_std: float = 0.0
    current_time_constant: float = 100.0
    mass: Any = (1.0, 1.0)
    added_mass: Any = (1.0, 1.0)
    damping: Any = (1.0, 1.0)
    thruster_gain: Any = (1.0, 1.0)
    thruster_failure_probability: float = 0.0
    noise_scale: Any = (0.0, 0.0)

    _RANGES = (
        "current_speed",
        "current_direction",
        "current_elevation",
        "mass",
        "added_mass",
        "damping",
        "thruster_gain",
        "noise_scale",
    )

    def __post_init__(self) -> None:
        for name in self._RANGES:
            object.__setattr__(self, name, _intervals(getattr(self, name), name))
        for name in ("current_speed", "mass", "added_mass", "damping", "thruster_gain"):
            if min(a for a, _ in getattr(self, name)) < 0:
                raise ConfigurationError(f"{name} must be >= 0, got {getattr(self, name)}")
        if min(a for a, _ in self.mass) <= 0:
            raise ConfigurationError(f"mass factors must be positive, got {self.mass}")
        if min(a for a, _ in self.noise_scale) < 0:
            raise ConfigurationError(f"noise_scale must be >= 0, got {self.noise_scale}")
        p = float(self.thruster_failure_probability)
        if not 0.0 <= p <= 1.0:
            raise ConfigurationError(f"thruster_failure_probability must be in [0, 1], got {p}")
        if self.current_speed_std < 0 or self.current_direction_std < 0:
            raise ConfigurationError("current stds must be >= 0")
        if not self.current_time_constant > 0:
            raise ConfigurationError("current_time_constant must be positive")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-ready)."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True)
class DomainRandomization:
    """Per-episode randomisation of current, plant mismatch and noise, with a split.

    Attributes:
        train: Ranges of the training split.
        eval: Ranges of the evaluation split (disjoint or wider).
        split: Which split the env draws from: ``"train"`` or ``"eval"``.
        noise: Base noise that ``noise_scale`` multiplies, if the env has no
            ``observation_noise`` of its own (:data:`DEFAULT_SENSOR_NOISE`).
    """

    train: RandomizationRanges = field(default_factory=RandomizationRanges)
    eval: RandomizationRanges = field(default_factory=RandomizationRanges)
    split: str = "train"
    noise: ObservationNoise = DEFAULT_SENSOR_NOISE

    def __post_init__(self) -> None:
        if self.split not in ("train", "eval"):
            raise ConfigurationError(f"split must be 'train' or 'eval', got {self.split!r}")
        for name in ("train", "eval"):
            value = getattr(self, name)
            if isinstance(value, dict):
                object.__setattr__(self, name, RandomizationRanges(**value))
        object.__setattr__(self, "noise", ObservationNoise.parse(self.noise))

    @property
    def ranges(self) -> RandomizationRanges:
        """The ranges of the active split."""
        return self.train if self.split == "train" else self.eval

    def with_split(self, split: str) -> DomainRandomization:
        """The same config drawing from ``split``."""
        return DomainRandomization(self.train, self.eval, split, self.noise)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form, the format :meth:`from_file` reads."""
        return {
            "train": self.train.to_dict(),
            "eval": self.eval.to_dict(),
            "split": self.split,
            "noise": asdict(self.noise),
        }

    @classmethod
    def named(cls, name: str, split: str = "train") -> DomainRandomization:
        """A config of :data:`RANDOMIZATIONS`; ``"name:eval"`` selects the eval split."""
        if ":" in name:
            name, split = name.split(":", 1)
        if name not in RANDOMIZATIONS:
            raise ConfigurationError(
                f"unknown randomization {name!r}; named configs: {sorted(RANDOMIZATIONS)}"
            )
        return RANDOMIZATIONS[name].with_split(split)

    @classmethod
    def from_file(cls, path: str | Path) -> DomainRandomization:
        """Read a JSON file of the :meth:`to_dict` form."""
        with Path(path).open() as f:
            return cls.parse(json.load(f))

    @classmethod
    def parse(cls, value: Any) -> DomainRandomization | None:
        """``None``, a config, a name (``"ocean"``, ``"ocean:eval"``), a dict or a path.

        Raises:
            ConfigurationError: For an unknown name, a missing file or bad ranges.
        """
        if value is None or isinstance(value, DomainRandomization):
            return value
        if isinstance(value, dict):
            value = dict(value)
            if "name" in value:
                return cls.named(value.pop("name"), value.pop("split", "train"))
            noise = ObservationNoise.parse(value.pop("noise", DEFAULT_SENSOR_NOISE))
            return cls(noise=noise, **value)
        if isinstance(value, Path) or (isinstance(value, str) and value.endswith(".json")):
            if not Path(value).is_file():
                raise ConfigurationError(f"randomization file {value} not found")
            return cls.from_file(value)
        if isinstance(value, str):
            return cls.named(value)
        raise ConfigurationError(
            f"randomization must be None, a name, a dict, a JSON path or a "
            f"DomainRandomization, got {value!r}"
        )


_NARROW, _WIDE = ((0.9, 1.1),), ((0.8, 0.9), (1.1, 1.2))

RANDOMIZATIONS: dict[str, DomainRandomization] = {
    "ocean": DomainRandomization(
        train=RandomizationRanges(
            current_speed=(0.0, 0.3),
            current_speed_std=0.02,
            current_direction_std=0.1,
            mass=_NARROW,
            added_mass=_NARROW,
            damping=((0.8, 1.2),),
            thruster_gain=_NARROW,
            noise_scale=(0.0, 1.0),
        ),
        eval=RandomizationRanges(
            current_speed=(0.3, 0.5),
            current_speed_std=0.02,
            current_direction_std=0.1,
            mass=_WIDE,
            added_mass=_WIDE,
            damping=((0.6, 0.8), (1.2, 1.4)),
            thruster_gain=_WIDE,
            thruster_failure_probability=0.1,
            noise_scale=(1.0, 2.0),
        ),
    ),
    "current": DomainRandomization(
        train=RandomizationRanges(current_speed=(0.0, 0.3)),
        eval=RandomizationRanges(current_speed=(0.3, 0.5)),
    ),
    "mismatch": DomainRandomization(
        train=RandomizationRanges(
            mass=_NARROW, added_mass=_NARROW, damping=((0.8, 1.2),), thruster_gain=_NARROW
        ),
        eval=RandomizationRanges(
            mass=_WIDE,
            added_mass=_WIDE,
            damping=((0.6, 0.8), (1.2, 1.4)),
            thruster_gain=_WIDE,
            thruster_failure_probability=0.1,
        ),
    ),
    "noise": DomainRandomization(
        train=RandomizationRanges(noise_scale=(0.0, 1.0)),
        eval=RandomizationRanges(noise_scale=(1.0, 2.0)),
    ),
}
"""Named configs. ``"ocean"``: train on currents 0-0.3 m/s, +-10 % mass, added mass
and thruster gains, +-20 % damping, noise level 0-1; evaluate on the disjoint
0.3-0.5 m/s, 10-20 % off, 20-40 % off damping, a 10 % chance of a failed thruster and
noise level 1-2. ``"current"``, ``"mismatch"``, ``"noise"``: one of the three alone
(the same ranges). Currents have a uniform direction in the horizontal plane and,
in ``"ocean"``, vary slowly (Gauss-Markov, std 0.02 m/s and 0.1 rad, 100 s)."""


# ------------------------------------------------------------- conditions
class OceanConditions:
    """The plant, current and sensor of one env (see the module docstring).

    Args:
        model: The nominal model (kept by the env as ``env.model``).
        structure: The env's ``observation_structure`` (for ``observation_std``).
        current: ``None``, a 3-vector [m/s] or a current model.
        plant_params: Parameters of the plant, or ``None`` for the nominal ones.
        observation_noise: See :meth:`ObservationNoise.parse`.
        randomization: See :meth:`DomainRandomization.parse`.
        feedback: ``"true"`` or ``"estimated"``: the state the env offers the filter
            and the controllers as ``feedback_state``.

    Raises:
        ConfigurationError: For bad values or a plant whose geometry differs.
    """

    def __init__(
        self,
        model: AIAUV,
        structure: dict[str, int],
        current: Any = None,
        plant_params: VehicleParams | None = None,
        observation_noise: Any = None,
        randomization: Any = None,
        feedback: str = "true",
    ) -> None:
        if feedback not in FEEDBACK_MODES:
            raise ConfigurationError(f"feedback must be one of {FEEDBACK_MODES}, got {feedback!r}")
        self.model = model
        self.feedback = feedback
        self.n_state = model.n_state
        self.current_model = copy.deepcopy(as_current_model(current))
        if plant_params is not None and not isinstance(plant_params, VehicleParams):
            raise ConfigurationError(
                f"plant_params must be VehicleParams, got {type(plant_params).__name__}"
            )
        self.plant_params = plant_params
        if plant_params is not None:
            _check_geometry(model.params, plant_params)
        self.randomization = DomainRandomization.parse(randomization)
        self.noise = ObservationNoise.parse(observation_noise)
        self.state_structure = state_structure(model.n_joints)
        base_noise = self.noise
        if base_noise is None and self.randomization is not None:
            base_noise = self.randomization.noise
        self._std0 = self._bias = self._obs_std0 = None
        self._renormalise = False
        if base_noise is not None:
            self._std0, self._bias = base_noise.arrays(self.state_structure)
            self._obs_std0 = base_noise.observation_arrays(dict(structure))
            self._renormalise = bool(np.any(self._std0[3:7]) or np.any(self._bias[3:7]))
        self.delay = int(base_noise.delay) if base_noise is not None else 0
        self._std, self._obs_std = self._std0, self._obs_std0
        self.mismatch = plant_params is not None or self.randomization is not None
        self.active = self.mismatch or self.current_model is not None
        self.noisy = base_noise is not None
        self.plant = self._make_plant(plant_params) if self.active else model
        self._current = self.current_model
        if self._current is not None:
            self.plant.set_current(self._current.velocity)
        self.episode: dict[str, Any] = {}
        self._rng = np.random.default_rng()
        self._history: deque = deque(maxlen=self.delay + 1)
        self._estimate: np.ndarray | None = None

    def _make_plant(self, params: VehicleParams | None) -> AIAUV:
        return AIAUV(
            self.model.params if params is None else params,
            integrator=self.model.integrator,
            max_substep=self.model.max_substep,
        )

    # ------------------------------------------------------------- reset
    def reset(self, seed: int | None) -> None:
        """Seed (when ``seed`` is given) and draw this episode's conditions."""
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_SEED_KEY,)))
        if not (self.active or self.noisy):
            return
        self.episode = {}
        current = self.current_model
        if self.randomization is not None:
            r = self.randomization.ranges
            current = self._draw_current(r)
            self.plant = self._make_plant(self._draw_plant(r))
            if self._std0 is not None:
                scale = _draw(r.noise_scale, self._rng)
                self._std = scale * self._std0
                if self._obs_std0 is not None:
                    self._obs_std = scale * self._obs_std0
                self.episode["noise_scale"] = scale
            self.episode["split"] = self.randomization.split
        if current is not None:
            current.reset(self._rng)
        self._current = current
        self.episode["current_model"] = current
        if self.active:
            self.plant.set_current(np.zeros(3) if current is None else current.velocity)
        self._history.clear()
        self._estimate = None

    def _draw_current(self, r: RandomizationRanges) -> CurrentModel | None:
        rng = self._rng
        speed = _draw(r.current_speed, rng)
        direction = _draw(r.current_direction, rng)
        elevation = _draw(r.current_elevation, rng)
        if speed == 0.0 and r.current_speed_std == 0.0:
            return self.current_model
        if r.current_speed_std == 0.0 and r.current_direction_std == 0.0:
            cg = math.cos(elevation)
            v = speed * np.array(
                [cg * math.cos(direction), cg * math.sin(direction), math.sin(elevation)]
            )
            return ConstantCurrent(v)
        return GaussMarkovCurrent(
            mean_speed=speed,
            speed_std=r.current_speed_std,
            speed_time_constant=r.current_time_constant,
            speed_bounds=(0.0, max(2.0 * speed, speed + 4.0 * r.current_speed_std)),
            mean_direction=direction,
            direction_std=r.current_direction_std,
            direction_time_constant=r.current_time_constant,
            mean_elevation=elevation,
            random_start=False,
        )

    def _draw_plant(self, r: RandomizationRanges) -> VehicleParams:
        rng = self._rng
        base = self.model.params if self.plant_params is None else self.plant_params
        n_thr = base.n_thrusters
        factors = {
            "mass": _draw(r.mass, rng),
            "added_mass": _draw(r.added_mass, rng),
            "damping": _draw(r.damping, rng),
        }
        gains = np.array([_draw(r.thruster_gain, rng) for _ in range(n_thr)])
        fails = rng.uniform() < r.thruster_failure_probability
        failed = [int(rng.integers(n_thr))] if fails else []
        self.episode.update(factors, thruster_gains=gains, failed_thrusters=failed)
        return base.perturbed(thruster_gains=gains, failed_thrusters=failed, **factors)

    # -------------------------------------------------------------- step
    @property
    def current_velocity(self) -> np.ndarray:
        """Current velocity acting on the plant now, world frame [m/s]. Shape (3,)."""
        return self.plant.current if self.active else np.zeros(3)

    def advance(self, dt: float) -> None:
        """After a plant step: move the current model on by ``dt`` and hand it to the plant."""
        current = self._current
        if current is not None and not isinstance(current, ConstantCurrent):
            current.step(dt)
            self.plant.set_current(current.velocity)

    def sense(self, x: np.ndarray) -> np.ndarray:
        """The estimate x_hat of the true state ``x`` now: delayed, biased, noisy. Shape (29,).

        Called once per observation (reset and every step); the env computes the
        observation at the returned state.
        """
        self._history.append(x.copy())
        true = self._history[0]
        est = true + self._bias + self._std * self._rng.normal(size=true.shape[0])
        if self._renormalise:
            norm = math.sqrt(float(est[3:7] @ est[3:7]))
            est[3:7] = est[3:7] / norm if norm > 1e-9 else true[3:7]
        self._estimate = est
        return est.copy()

    def perturb(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` plus the extra per-block noise ``observation_std`` (if any), float64."""
        if self._obs_std is None:
            return obs
        return obs + self._obs_std * self._rng.normal(size=obs.shape[0])

    def estimated_state(self, true_state: np.ndarray) -> np.ndarray:
        """The last :meth:`sense` estimate (the true state before any, or without noise)."""
        if self._estimate is None:
            return true_state.copy()
        return self._estimate.copy()

    def info(self) -> dict[str, Any]:
        """What the step info reports about the conditions (only when they are on)."""
        out: dict[str, Any] = {}
        if self.active:
            out["current"] = self.plant.current
        return out


def _check_geometry(nominal: VehicleParams, plant: VehicleParams) -> None:
    same = (
        plant.n_links == nominal.n_links
        and plant.n_thrusters == nominal.n_thrusters
        and np.array_equal(plant.link_lengths, nominal.link_lengths)
        and np.array_equal(plant.joint_axes, nominal.joint_axes)
    )
    if not same:
        raise ConfigurationError(
            "plant_params must have the nominal vehicle's links, joint axes and thruster "
            "count (the env measures barriers and rewards with the nominal kinematics); "
            "masses, hydrodynamics and thruster gains may differ"
        )
