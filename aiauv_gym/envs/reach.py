"""End-effector reaching task with an obstacle: ``aiauv_gym/AIAUVReach-v1``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from aiauv_gym.envs.base import AIAUVBaseEnv, EpisodeSpec, TargetPose, _check_weight
from aiauv_gym.envs.config import (
    REACH_GROUPS,
    ReachEpisodeConfig,
    ReachRewardConfig,
    groups_of,
    resolve_keywords,
)
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import vecops


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a short vector, summed in a fixed order (``model.vecops``)."""
    return vecops.norm(v)


def _check_scale(value: float, name: str) -> float:
    value = float(value)
    if not (value > 0 and math.isfinite(value)):
        raise ConfigurationError(f"{name} must be positive and finite, got {value}")
    return value


class AIAUVReachEnv(AIAUVBaseEnv):
    r"""Drive the end-effector of a floating 9-link underwater snake robot to a target pose.

    ## Description
    The vehicle is the Eelume-class articulated intervention AUV of the thesis
    (9 links, 8 revolute joints alternating yaw and pitch, 7 thrusters), simulated
    with its full hydrodynamic multibody model (:class:`aiauv_gym.model.AIAUV`: added
    mass, damping, restoring forces). Each episode draws a target pose for the
    end-effector (the head tip) 0.3-0.8 m from where it starts and a spherical obstacle
    roughly between the two. The agent commands end-effector set-points tracked by
    the CLF-ECBF QP controller (default), or the 7 thruster forces and 8 joint
    torques, or their changes. Three kinds of safety barrier, the same classes the
    CLF-ECBF controller uses, define the safe set: the end-effector stays outside the sphere (plus a
    margin), the actuation index det(B B^T) stays above ``sigma_min`` (away from
    actuator singularities), and every joint stays inside its limits (+-60 deg).

    ## Action Space
    Chosen with ``action_mode`` (:mod:`aiauv_gym.envs.actions`); every mode ends in
    the input box |u| <= 50, |u_k - u_{k-1}| <= ``rate_limit * dt`` (5 per step).

    * ``"task"`` (default): ``Box(-1, 1, (6,), float32)``, an end-effector set-point
      offset in the base frame, tracked by the thesis's hierarchical CLF-ECBF QP
      controller with the barriers in its first level (the QP is the safety filter;
      ``task_barriers=False`` removes them). ``info["task"]`` reports the set-points,
      the QP's status and fallback, and how far the barriers moved the input from the
      barrier-free QP's (``docs/api.md``).

      ====  ======================================================  =====  =====  =====
      Num   Action                                                  Min    Max    Unit
      ====  ======================================================  =====  =====  =====
      0-2   position set-point p_e + R_b (0.1 a), base-frame axes   -1     1      0.1 m
      3-5   attitude set-point: turn q_e by R_b (0.2 a) (rot. vec)  -1     1      0.2 rad
      ====  ======================================================  =====  =====  =====

    * ``"task_rates"``: ``Box(-1, 1, (6,), float32)``, the rate of a persistent
      end-effector set-point tracked by the same QP: ``p_sp += R_b (0.01 a[:3])`` and
      ``q_sp`` turned by ``R_b (0.02 a[3:])`` per step, ``a = 0`` holds it, and a leash
      keeps it within 0.1 m and 0.2 rad of the end-effector (``task_leash``). Adds
      the observation blocks ``setpoint_position_error`` ``R_b^T (p_sp - p_d)`` [m]
      and ``setpoint_attitude_error`` ``R_b^T rotvec(q_sp q_d*)`` [rad] at the end.
      The interface ``train.py`` learns with (``hyperparams/*.yml``).
    * ``"inputs"``: ``Box(-1, 1, (15,), float32)``, ``u = 50 a`` then clipped into the
      box: thruster forces (0-6) [50 N] and joint torques (7-14) [50 N m].
    * ``"input_rates"``: ``Box(-1, 1, (15,), float32)``, ``u_k = clip(u_{k-1} + 5 a,
      -50, 50)`` (inputs in the same order): never clipped by the rate bound.

    Why ``"task"`` is the default: on the same 5 seeded episodes
    (``scripts/compare_action_modes.py``, ``docs/results.md``) the fixed linear
    policy ``a = -10 (position error, attitude error)`` reaches every target in task
    mode with no violation, while zero and random actions in the input modes never
    succeed (random inputs leave the valid domain within 8-10 steps unfiltered).
    For *learning*, ``"task_rates"`` with ``observation_blocks`` holding the four
    error blocks is what PPO learns with (``docs/results.md``: white exploration
    noise on ``"task"`` actions averages out into a random walk, and 60 observation
    entries the task does not need slowed PPO down); it stays an option, not the
    default, so that v1's action and observation spaces do not change.

    ## Observation Space
    ``Box(-bound, bound, (70,), float32)`` (76 in ``"task_rates"`` mode);
    ``env.unwrapped.observation_structure`` maps each block's name to its length, in
    this order; ``observation_blocks=[...]`` keeps the named blocks only. Every
    vector is in the base frame (the start yaw is uniform in +-pi, so world-frame
    errors would hide the task's symmetry); no world position is observed.
    Observations are clipped to the bound: 1 where not said, ``max_joint_angle``,
    ``max_speed``, ``max_distance + 10``, pi for ``setpoint_attitude_error``.
    With ``observation_noise`` (:class:`~aiauv_gym.envs.ocean.ObservationNoise`) every
    entry is computed at the estimated state ``estimated_state`` (the delayed state
    plus sensor bias and noise) instead of the true state; the previous input stays
    exact.

    =======  ===========================  ============================================  =====
    Index    Name                         Observation                                   Unit
    =======  ===========================  ============================================  =====
    0-2      gravity_direction            R_b^T (0, 0, -1), world down in the base frame  -
    3-10     joint_angles                 theta_1..8                                    rad
    11-13    base_linear_velocity         v_b, base frame                               m/s
    14-16    base_angular_velocity        omega_b, base frame                           rad/s
    17-24    joint_velocities             theta_dot                                     rad/s
    25-27    ee_position_error            R_b^T (p_e - p_d)                             m
    28-30    ee_attitude_error            R_b^T vec(q_e (x) q_d*) (current minus desired)  -
    31-33    obstacle_relative_position   R_b^T (c - p_e)                               m
    34-36    base_position_error          R_b^T (p_b - p_b,0)                           m
    37-54    barrier_values               tanh(h / s): obstacle1 (s 0.5 m), actuation    -
                                          index (s 0.2), joint{i}_lower, _upper (0.5 rad)
    55-69    previous_input               applied input of the last step / 50           -
    70-72    setpoint_position_error      ``"task_rates"`` only: R_b^T (p_sp - p_d)     m
    73-75    setpoint_attitude_error      ``"task_rates"`` only: R_b^T rotvec(q_sp q_d*)  rad
    =======  ===========================  ============================================  =====

    ## Rewards
    ``reward`` = the sum of the named terms below, each in ``info["reward_terms"]``
    and ``info["reward_<name>"]``; d = ||p_e - p_d|| [m], e = ||eps~|| (sine of half
    the attitude error angle). Every term moves with the state or the input, none is a
    constant per step (there is no alive bonus: the tracking terms are >= 0, so ending
    an episode early forfeits them).

    ===============  ==================================================  =============  =========
    term             formula                                             range / step   default
    ===============  ==================================================  =============  =========
    position         w_position (1 - tanh(d / position_scale))           [0, 1]         1, 0.5 m
    precision        w_precision exp(-(d / precision_scale)^2)           [0, 1]         1, 0.05 m
    attitude         w_attitude (1 - tanh(e / attitude_scale))           [0, 0.5]       0.5, 0.1
    progress         w_progress (gamma Phi(s') - Phi(s)),                about +-1      1, 0.025 m
                     Phi = -(d + attitude_weight e) / progress_scale,
                     Phi(terminal) = 0
    effort           -w_effort mean((u / 50)^2)                          [-0.1, 0]      0.1
    rate             -w_rate mean((du / du_max)^2)                       [-0.1, 0]      0.1
    success          w_success while d < 5 cm and e < 0.1                {0, 1}         1
    qp_correction    task mode: -correction_penalty ||(u - u_nom)/50||^2  [-0.06, 0]     0.1
    ===============  ==================================================  =============  =========

    (``qp_correction``: both inputs lie in the same rate box, 2 x 5 N wide, so each
    entry of ``(u - u_nom) / 50`` is at most 0.2.) ``progress`` is potential-based
    shaping (Ng, Harada, Russell 1999): its sum over an episode is
    ``Phi(s_T) - Phi(s_0)`` with ``progress_gamma = 1`` (default); with
    ``progress_gamma`` equal to the learner's discount it leaves the optimal policy
    unchanged exactly, but then ``(gamma - 1) Phi > 0`` pays for staying far away in
    the undiscounted return (a random policy under the filter that drifts 6 m away
    scored more than the zero policy). Under the ``SafetyFilter``,
    ``SafetyFilter(env, correction_penalty=w)`` adds the filter's
    ``filter_correction`` term (the input modes' counterpart of ``qp_correction``).

    ## Cost (safe RL)
    ``info["cost"] = 1.0`` when any barrier h_k < 0 after the step, else 0.0;
    ``info["barriers"]`` holds every h_k by name and ``info["min_barrier"]`` the least.

    ## Starting State
    Base at the origin, yaw uniform in +-pi, joints at (pi/6, 0) x 4 plus uniform
    noise +-``joint_noise``, at rest, zero previous input. Start states are redrawn
    until every barrier exceeds ``reset_margin``. ``reset(options=...)`` can fix
    ``"target"``, ``"obstacles"`` and ``"state"`` (see :meth:`AIAUVBaseEnv.reset`).

    ## Episode End
    * Truncation: 600 steps (60 s) through ``max_episode_steps`` of the registration.
    * Termination: leaving the valid domain (a joint beyond ``max_joint_angle``, a
      velocity beyond ``max_speed``, the base ``max_distance`` from its start, or a
      diverged integration, ``info["diverged"]``); with
      ``terminate_on_violation=True`` also any barrier h < 0.

    ## Arguments
    ``gymnasium.make("aiauv_gym/AIAUVReach-v1", **kwargs)`` accepts every argument of
    this class and of :class:`AIAUVBaseEnv` (``dt``, ``max_substep``,
    ``rate_limit``, ``sigma_min``, ``obstacle_margin``, ``reset_margin``,
    ``terminate_on_violation``, ...), plus:

    Args:
        w_position: Weight of the position term.
        position_scale: Distance scale of the position term [m].
        w_precision: Weight of the precision term.
        precision_scale: Distance scale of the precision term [m].
        w_attitude: Weight of the attitude term.
        attitude_scale: Scale of the attitude term (norm of eps~).
        w_progress: Weight of the progress (shaping) term.
        progress_scale: Distance scale of the potential Phi [m].
        progress_gamma: Discount in the shaping term, in (0, 1].
        attitude_weight: Weight [m] of the attitude error in the potential.
        w_effort: Weight of the effort term.
        w_rate: Weight of the input-rate term.
        w_success: Bonus per step inside the success region.
        success_tolerance: Position tolerance of success [m].
        attitude_tolerance: Attitude tolerance of success (norm of eps~).
        target_distance: Range of the start-to-target distance [m].
        target_rotation: Largest target rotation from the start attitude [rad].
        obstacle_radius: Range of the obstacle radius [m].
        joint_noise: Half-width of the start joint-angle noise [rad].
        reward: ``w_position`` ... ``attitude_tolerance`` as one
            :class:`~aiauv_gym.envs.config.ReachRewardConfig` (or dict); the flat
            keywords stay accepted.
        episode: ``target_distance`` ... ``joint_noise`` as a
            :class:`~aiauv_gym.envs.config.ReachEpisodeConfig`.
        **kwargs: Passed to :class:`AIAUVBaseEnv`.

    ## Version History
    * v1 (0.2.0): action modes (default ``"task"``), base-frame observation (70
      entries), bounded reward terms with potential-based progress, ocean options;
      0.3.0 adds the ``"task_rates"`` mode and ``observation_blocks`` (the defaults
      are unchanged).
    * v0 (0.1.0): 15 input actions, 71-entry world-frame observation, unbounded
      tracking reward; removed (``gym.make`` of it raises ``DeprecatedEnv``).
    """

    def __init__(
        self,
        w_position: float = 1.0,
        position_scale: float = 0.5,
        w_precision: float = 1.0,
        precision_scale: float = 0.05,
        w_attitude: float = 0.5,
        attitude_scale: float = 0.1,
        w_progress: float = 1.0,
        progress_scale: float = 0.025,
        progress_gamma: float = 1.0,
        attitude_weight: float = 0.5,
        w_effort: float = 0.1,
        w_rate: float = 0.1,
        w_success: float = 1.0,
        success_tolerance: float = 0.05,
        attitude_tolerance: float = 0.1,
        target_distance: tuple[float, float] = (0.3, 0.8),
        target_rotation: float = 0.3,
        obstacle_radius: tuple[float, float] = (0.08, 0.15),
        joint_noise: float = 0.15,
        reward: ReachRewardConfig | Mapping[str, Any] | None = None,
        episode: ReachEpisodeConfig | Mapping[str, Any] | None = None,
        **kwargs,
    ) -> None:
        kw = resolve_keywords(AIAUVReachEnv.__init__, locals(), REACH_GROUPS)
        self._reach_kwargs = kw
        (
            w_position,
            position_scale,
            w_precision,
            precision_scale,
            w_attitude,
            attitude_scale,
            w_progress,
            progress_scale,
            progress_gamma,
            attitude_weight,
            w_effort,
            w_rate,
            w_success,
            success_tolerance,
            attitude_tolerance,
            target_distance,
            target_rotation,
            obstacle_radius,
            joint_noise,
        ) = (kw[f.name] for cls in REACH_GROUPS.values() for f in dataclasses.fields(cls))
        self.w_position = _check_weight(w_position, "w_position")
        self.position_scale = _check_scale(position_scale, "position_scale")
        self.w_precision = _check_weight(w_precision, "w_precision")
        self.precision_scale = _check_scale(precision_scale, "precision_scale")
        self.w_attitude = _check_weight(w_attitude, "w_attitude")
        self.attitude_scale = _check_scale(attitude_scale, "attitude_scale")
        self.w_progress = _check_weight(w_progress, "w_progress")
        self.progress_scale = _check_scale(progress_scale, "progress_scale")
        self.progress_gamma = float(progress_gamma)
        if not 0.0 < self.progress_gamma <= 1.0:
            raise ConfigurationError(f"progress_gamma must be in (0, 1], got {progress_gamma}")
        self.attitude_weight = _check_weight(attitude_weight, "attitude_weight")
        self.w_effort = _check_weight(w_effort, "w_effort")
        self.w_rate = _check_weight(w_rate, "w_rate")
        self.w_success = _check_weight(w_success, "w_success")
        self.success_tolerance = float(success_tolerance)
        self.attitude_tolerance = float(attitude_tolerance)
        self.target_distance = (float(target_distance[0]), float(target_distance[1]))
        self.target_rotation = float(target_rotation)
        self.obstacle_radius = (float(obstacle_radius[0]), float(obstacle_radius[1]))
        self.joint_noise = float(joint_noise)
        super().__init__(**kwargs)

    @property
    def config(self) -> dict[str, Any]:
        """The env's keyword groups, the reach task's ``reward`` and ``episode`` included."""
        return {**super().config, **groups_of(self._reach_kwargs, REACH_GROUPS)}

    def _sample_episode(self) -> EpisodeSpec:
        rng = self.np_random
        x = self._sample_start_state(self.joint_noise, np.pi)
        start = self._ee_pose(x)
        target = TargetPose(
            start.position + rng.uniform(*self.target_distance) * self._random_unit(),
            self._rotate(start.quaternion, self.target_rotation),
        )
        return EpisodeSpec(x, target, [self._sample_obstacle(start.position, target.position)])

    def _sample_obstacle(self, start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, float]:
        """A sphere near the start-to-target segment, clear of both ends."""
        rng = self.np_random
        for _ in range(100):
            radius = rng.uniform(*self.obstacle_radius)
            centre = start + rng.uniform(0.3, 0.7) * (goal - start) + 0.15 * self._random_unit()
            clearance = radius + self.obstacle_margin + 0.05
            d_start, d_goal = start - centre, goal - centre
            # np.linalg.norm's arithmetic (sqrt of the dot product), without its overhead
            if min(math.sqrt(d_start.dot(d_start)), math.sqrt(d_goal.dot(d_goal))) > clearance:
                return centre, radius
        return start + 2.0 * (goal - start), self.obstacle_radius[0]

    def _success(self) -> bool:
        return bool(
            _norm(self._pos_err) < self.success_tolerance
            and _norm(self._att_err) < self.attitude_tolerance
        )

    def _potential(self) -> float:
        """Phi = -(||p_e - p_d|| + attitude_weight ||eps~||) / progress_scale."""
        err = _norm(self._pos_err) + self.attitude_weight * _norm(self._att_err)
        return -err / self.progress_scale

    def _on_reset(self) -> None:
        self._phi = self._potential()

    def _reward_terms(self, u: np.ndarray, du: np.ndarray, terminated: bool) -> dict[str, float]:
        err = _norm(self._pos_err)
        att = _norm(self._att_err)
        rate_scale = min(self.du_max, 2.0 * self.input_limit)
        m = u.size
        phi = 0.0 if terminated else self._potential()  # Phi(terminal) = 0 (Ng et al. 1999)
        progress = self.w_progress * (self.progress_gamma * phi - self._phi)
        self._phi = phi
        return {
            "position": self.w_position * (1.0 - math.tanh(err / self.position_scale)),
            "precision": self.w_precision * math.exp(-((err / self.precision_scale) ** 2)),
            "attitude": self.w_attitude * (1.0 - math.tanh(att / self.attitude_scale)),
            "progress": progress,
            # mean of squares as a dot product (np.mean costs microseconds per call)
            "effort": -self.w_effort * vecops.dot(u, u) / (m * self.input_limit**2),
            "rate": -self.w_rate * vecops.dot(du, du) / (m * rate_scale**2),
            "success": self.w_success * float(self._success()),
        }
