"""Station keeping against disturbances: ``aiauv_gym/AIAUVStationKeeping-v0``."""

from __future__ import annotations

import math

import numpy as np

from aiauv_gym.envs.base import EpisodeSpec, _check_weight
from aiauv_gym.envs.reach import AIAUVReachEnv, _check_scale


class AIAUVStationKeepingEnv(AIAUVReachEnv):
    r"""Hold the base position and the end-effector pose while the water kicks the vehicle.

    ## Description
    The vehicle of :class:`~aiauv_gym.envs.reach.AIAUVReachEnv` starts at rest; the
    target is the start pose of the end-effector and the start position of the base.
    At every step, with probability ``kick_probability``, a disturbance adds a random
    velocity (normal, std ``kick_std`` [m/s] and [rad/s] per axis) to the base twist,
    standing for waves and turbulence. A spherical obstacle sits 0.25-0.5 m from the
    end-effector. The kicks are not in the model that the barriers (and the safety
    filter) use, so forward invariance of the safe set is not guaranteed here.

    ## Action Space
    As :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`: ``action_mode="task"`` (default;
    end-effector set-point offsets, the QP holds the base at its start), ``"inputs"``
    or ``"input_rates"``.

    ## Observation Space
    As :class:`~aiauv_gym.envs.reach.AIAUVReachEnv` (70 entries, same table and
    ``observation_structure``); the target is the start pose.

    ## Rewards
    The reach terms (same table) plus ``base = w_base (1 - tanh(||p_b - p_b,0|| /
    base_scale))`` in [0, w_base] (``base_scale`` 0.3 m); success when the end-effector
    is within tolerance and the base within ``base_tolerance`` [m].

    ## Cost (safe RL)
    ``info["cost"] = 1.0`` when any barrier h_k < 0, else 0.0; values in
    ``info["barriers"]``.

    ## Starting State
    As the reach task; target = start pose.

    ## Episode End
    As the reach task (600 steps, valid domain, optional termination on violation).

    ## Arguments
    Every argument of :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`, plus:

    Args:
        w_base: Weight of the bounded base-position term.
        base_scale: Distance scale of the base term [m].
        base_tolerance: Base position tolerance of success [m].
        kick_probability: Chance of a velocity kick per step.
        kick_std: Standard deviation of a kick per axis [m/s], [rad/s].
        obstacle_distance: Range of the obstacle's distance from the end-effector [m].
        **kwargs: Passed to :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`.

    ## Version History
    * v0: initial version.
    """

    def __init__(
        self,
        w_base: float = 1.0,
        base_scale: float = 0.3,
        base_tolerance: float = 0.1,
        kick_probability: float = 0.05,
        kick_std: float = 0.05,
        obstacle_distance: tuple[float, float] = (0.25, 0.5),
        **kwargs,
    ) -> None:
        self.w_base = _check_weight(w_base, "w_base")
        self.base_scale = _check_scale(base_scale, "base_scale")
        self.base_tolerance = float(base_tolerance)
        self.kick_probability = _check_weight(kick_probability, "kick_probability")
        self.kick_std = _check_weight(kick_std, "kick_std")
        self.obstacle_distance = (float(obstacle_distance[0]), float(obstacle_distance[1]))
        super().__init__(**kwargs)

    def _sample_episode(self) -> EpisodeSpec:
        rng = self.np_random
        x = self._sample_start_state(self.joint_noise, np.pi)
        start = self._ee_pose(x)
        radius = rng.uniform(*self.obstacle_radius)
        dist = rng.uniform(*self.obstacle_distance) + radius
        centre = start.position + dist * self._random_unit()
        return EpisodeSpec(x, start, [(centre, radius)])

    def _disturb(self, x: np.ndarray) -> np.ndarray:
        if self.np_random.uniform() >= self.kick_probability:
            return x
        out = x.copy()
        n_c = self.model.n_config
        out[n_c : n_c + 6] += self.kick_std * self.np_random.normal(size=6)
        return out

    def _base_error(self) -> float:
        return float(np.linalg.norm(self._x[:3] - self._start_position))

    def _success(self) -> bool:
        return super()._success() and self._base_error() < self.base_tolerance

    def _reward_terms(self, u: np.ndarray, du: np.ndarray, terminated: bool) -> dict[str, float]:
        terms = super()._reward_terms(u, du, terminated)
        success = terms.pop("success")
        terms["base"] = self.w_base * (1.0 - math.tanh(self._base_error() / self.base_scale))
        terms["success"] = success
        return terms
