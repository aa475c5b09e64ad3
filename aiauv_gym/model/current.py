r"""Ocean current models: a world-frame current velocity that evolves in time.

The vehicle model takes the current as a velocity v_c [m/s] in the NWU world frame
(:meth:`aiauv_gym.model.AIAUV.set_current`), irrotational and held constant over each
model step. A current model says how v_c evolves between steps:

* :class:`ConstantCurrent` - a fixed velocity;
* :class:`GaussMarkovCurrent` - speed V_c, horizontal direction psi_c and elevation
  gamma_c each a first-order Gauss-Markov process (Fossen, *Handbook of Marine Craft
  Hydrodynamics and Motion Control*, 2011, Sec. 8.3),

  .. math::
      \dot V_c + V_c / T = w, \qquad V_{min} \le V_c \le V_{max},

  here mean-reverting about a mean value, integrated exactly over a step of length
  dt (an Ornstein-Uhlenbeck step): with a = exp(-dt / T),
  ``x+ = mean + a (x - mean) + std sqrt(1 - a^2) n``, n ~ N(0, 1), then saturated to
  the bounds as in Fossen. ``std`` is the stationary standard deviation. The velocity
  is ``V_c (cos gamma cos psi, cos gamma sin psi, sin gamma)``: psi about the world z
  axis (up) from north (x), gamma up from the horizontal plane.

A model is reset with a :class:`numpy.random.Generator` (the env passes its own
seeded one, so episodes are reproducible) and advanced with :meth:`CurrentModel.step`.
"""

from __future__ import annotations

import math

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.errors import ConfigurationError


class CurrentModel:
    """Base class: a world-frame current velocity that :meth:`step` advances."""

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Start a new realisation, drawing from ``rng`` where the model is random."""

    def step(self, dt: float) -> None:
        """Advance the current by ``dt`` [s]."""

    @property
    def velocity(self) -> np.ndarray:
        """Current velocity, NWU world frame [m/s]. Shape (3,)."""
        raise NotImplementedError

    @property
    def is_still(self) -> bool:
        """True when the current is zero now and stays zero (still water)."""
        return False


class ConstantCurrent(CurrentModel):
    """A constant current.

    Args:
        velocity: Current velocity, NWU world frame [m/s]. Shape (3,).
    """

    def __init__(self, velocity: object) -> None:
        self._v = as_vector(velocity, 3, "current velocity").copy()

    @property
    def velocity(self) -> np.ndarray:
        """The constant current velocity [m/s], a copy. Shape (3,)."""
        return self._v.copy()

    @property
    def is_still(self) -> bool:
        """True for a zero velocity."""
        return not bool(np.any(self._v))

    def __repr__(self) -> str:
        return f"ConstantCurrent({self._v.tolist()})"


def _check_process(name: str, std: float, time_constant: float) -> tuple[float, float]:
    std, time_constant = float(std), float(time_constant)
    if not (std >= 0 and math.isfinite(std)):
        raise ConfigurationError(f"{name}_std must be finite and >= 0, got {std}")
    if not (time_constant > 0 and math.isfinite(time_constant)):
        raise ConfigurationError(f"{name}_time_constant must be positive, got {time_constant}")
    return std, time_constant


class GaussMarkovCurrent(CurrentModel):
    """Slowly varying current: speed, direction and elevation as Gauss-Markov processes.

    Args:
        mean_speed: Mean current speed [m/s].
        speed_std: Stationary standard deviation of the speed [m/s].
        speed_time_constant: Correlation time T of the speed [s].
        speed_bounds: Saturation (V_min, V_max) of the speed [m/s], V_min >= 0.
        mean_direction: Mean horizontal direction psi_c [rad], about z (up) from north.
        direction_std: Stationary standard deviation of the direction [rad].
        direction_time_constant: Correlation time of the direction [s].
        mean_elevation: Mean elevation gamma_c above the horizontal plane [rad].
        elevation_std: Stationary standard deviation of the elevation [rad].
        elevation_time_constant: Correlation time of the elevation [s].
        elevation_bounds: Saturation of the elevation [rad].
        random_start: Draw the initial values from the stationary distribution at
            :meth:`reset` (otherwise start at the means).

    Raises:
        ConfigurationError: For negative deviations, non-positive time constants or
            empty bounds.
    """

    def __init__(
        self,
        mean_speed: float = 0.2,
        speed_std: float = 0.05,
        speed_time_constant: float = 100.0,
        speed_bounds: tuple[float, float] = (0.0, 1.0),
        mean_direction: float = 0.0,
        direction_std: float = 0.2,
        direction_time_constant: float = 200.0,
        mean_elevation: float = 0.0,
        elevation_std: float = 0.0,
        elevation_time_constant: float = 200.0,
        elevation_bounds: tuple[float, float] = (-math.pi / 2, math.pi / 2),
        random_start: bool = True,
    ) -> None:
        self.mean = np.array([mean_speed, mean_direction, mean_elevation], dtype=np.float64)
        if not np.all(np.isfinite(self.mean)):
            raise ConfigurationError(f"current means must be finite, got {self.mean}")
        stds, taus = zip(
            _check_process("speed", speed_std, speed_time_constant),
            _check_process("direction", direction_std, direction_time_constant),
            _check_process("elevation", elevation_std, elevation_time_constant),
            strict=True,
        )
        self.std = np.array(stds)
        self.time_constant = np.array(taus)
        lo = np.array([speed_bounds[0], -np.inf, elevation_bounds[0]], dtype=np.float64)
        hi = np.array([speed_bounds[1], np.inf, elevation_bounds[1]], dtype=np.float64)
        if lo[0] < 0 or np.any(lo > hi) or np.isnan(lo).any() or np.isnan(hi).any():
            raise ConfigurationError(
                f"need 0 <= V_min <= V_max and ordered elevation bounds, got speed "
                f"{speed_bounds}, elevation {elevation_bounds}"
            )
        if not (lo[0] <= mean_speed <= hi[0]):
            raise ConfigurationError(f"mean_speed {mean_speed} outside speed_bounds {speed_bounds}")
        self.lower, self.upper = lo, hi
        self._mean, self._lo, self._hi = self.mean.tolist(), lo.tolist(), hi.tolist()
        self.random_start = bool(random_start)
        self._rng = np.random.default_rng(0)
        self._dt = None
        self._s = self.mean.tolist()  # (speed, direction, elevation)
        self._v = self._velocity()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Restart at the means, or at a stationary draw when ``random_start``."""
        if rng is not None:
            self._rng = rng
        s = self.mean.copy()
        if self.random_start:
            s += self.std * self._rng.normal(size=3)
        self._s = np.minimum(np.maximum(s, self.lower), self.upper).tolist()
        self._v = self._velocity()

    def step(self, dt: float) -> None:
        """One exact Ornstein-Uhlenbeck step of length ``dt`` [s], then saturation."""
        if dt != self._dt:  # the step coefficients, cached per step length
            a = np.exp(-float(dt) / self.time_constant)
            self._coef = (a.tolist(), (self.std * np.sqrt(1.0 - a * a)).tolist())
            self._dt = dt
        a, g = self._coef
        n = self._rng.normal(size=3).tolist()
        mean, lo, hi = self._mean, self._lo, self._hi
        s = [
            min(max(mean[k] + a[k] * (self._s[k] - mean[k]) + g[k] * n[k], lo[k]), hi[k])
            for k in range(3)
        ]
        self._s = s
        self._v = self._velocity()

    def _velocity(self) -> np.ndarray:
        speed, psi, gamma = self._s
        cg = math.cos(gamma)
        return speed * np.array([cg * math.cos(psi), cg * math.sin(psi), math.sin(gamma)])

    @property
    def speed(self) -> float:
        """Current speed V_c [m/s]."""
        return float(self._s[0])

    @property
    def direction(self) -> float:
        """Horizontal direction psi_c [rad] about z (up) from north (x)."""
        return float(self._s[1])

    @property
    def elevation(self) -> float:
        """Elevation gamma_c [rad] above the horizontal plane."""
        return float(self._s[2])

    @property
    def velocity(self) -> np.ndarray:
        """Current velocity, NWU world frame [m/s], a copy. Shape (3,)."""
        return self._v.copy()

    def __repr__(self) -> str:
        return (
            f"GaussMarkovCurrent(mean_speed={self.mean[0]}, speed_std={self.std[0]}, "
            f"mean_direction={self.mean[1]}, direction_std={self.std[1]})"
        )


def as_current_model(current: object) -> CurrentModel | None:
    """``None``, a 3-vector [m/s] or a :class:`CurrentModel` as a current model.

    ``None`` and a zero vector mean still water (``None`` is returned).

    Raises:
        ConfigurationError: If ``current`` is none of these.
    """
    if current is None:
        return None
    if isinstance(current, CurrentModel):
        return None if current.is_still else current
    try:
        model = ConstantCurrent(current)
    except ValueError as err:
        raise ConfigurationError(
            f"current must be None, a 3-vector [m/s] (world frame) or a CurrentModel, "
            f"got {current!r}"
        ) from err
    return None if model.is_still else model
