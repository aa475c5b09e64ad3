"""Shared machinery of the AIAUV Gymnasium environments.

:class:`AIAUVBaseEnv` owns the vehicle model, the input scaling, the input and rate
bounds, the safety barriers (built from :mod:`aiauv_gym.control.barriers`, the same
objects the safety filter and the QP controller use), the observation, the cost
signal and rendering. A task subclass only says how a start state, a target and the
obstacles are drawn (:meth:`AIAUVBaseEnv._sample_episode`), which reward terms it
pays (:meth:`AIAUVBaseEnv._reward_terms`) and, optionally, what disturbance acts on
the vehicle (:meth:`AIAUVBaseEnv._disturb`).

Input bounds: the action becomes a commanded input ``u_cmd`` through the action
interface chosen with ``action_mode`` (:mod:`aiauv_gym.envs.actions`: ``"inputs"``,
``"input_rates"``, ``"task"``), and the applied input is ``u_cmd`` clipped into the box
``[max(-u_max, u_prev - du_max), min(u_max, u_prev + du_max)]`` (``u_max`` = the
model's ``input_limit``, 50 N / 50 N m; ``du_max = rate_limit * dt`` [N per step]).
:meth:`AIAUVBaseEnv.scale_action` is the one place where an action becomes
``(u_cmd, u)``, and :meth:`AIAUVBaseEnv.step` applies exactly that ``u`` (or the
input given to :meth:`AIAUVBaseEnv.set_next_input`). The box is the very box of
:meth:`aiauv_gym.control.hierarchy.HierarchicalQP.box`, so an input chosen by a QP
with the same ``u_max`` and ``du_max`` passes unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from aiauv_gym._validation import as_vector
from aiauv_gym.control.barriers import Barrier
from aiauv_gym.control.context import ControlContext, build_context
from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.control.safe_set import InputBox, SafeSet
from aiauv_gym.envs.actions import ACTION_MODES, make_action_interface
from aiauv_gym.envs.config import (
    BASE_GROUPS,
    DomainConfig,
    OceanConfig,
    SafetyConfig,
    TaskModeConfig,
    groups_of,
    resolve_keywords,
)
from aiauv_gym.envs.ocean import OceanConditions
from aiauv_gym.errors import ConfigurationError, NonFiniteError
from aiauv_gym.model import AIAUV, vecops
from aiauv_gym.model.rotations import attitude_error_quaternion, quat_multiply, rot_to_quat

THETA0 = np.array([np.pi / 6, 0.0] * 4)
"""Nominal joint angles [rad] of the thesis start (actuation index about 0.21)."""

COST_TYPES = ("indicator", "graded")
"""Safe-RL cost signals: 1 per violating step, or how far the barriers are crossed."""


class TargetPose(NamedTuple):
    """End-effector target pose.

    Attributes:
        position: Desired end-effector position, NWU world frame [m]. Shape (3,).
        quaternion: Desired attitude, unit quaternion (eta, eps), EE to world. Shape (4,).
    """

    position: np.ndarray
    quaternion: np.ndarray


class EpisodeSpec(NamedTuple):
    """What a task draws at reset: start state, target and obstacles."""

    state: np.ndarray
    target: TargetPose
    obstacles: list[tuple[np.ndarray, float]]


def attitude_error(q_d: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Vector part of q_d (x) q_e*, sign chosen with eta >= 0 (dimensionless). Shape (3,)."""
    return attitude_error_quaternion(q_d, rotation)[1:]


def _check_weight(value: float, name: str) -> float:
    value = float(value)
    if not (value >= 0 and math.isfinite(value)):
        raise ConfigurationError(f"{name} must be a finite number >= 0, got {value}")
    return value


class AIAUVBaseEnv(gym.Env):
    """Base class of the AIAUV environments (see the subclasses for the task docs).

    Args:
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        dt: Control period [s].
        max_substep: Largest integration substep of the model [s]. The default 0.025
            (four RK4 substeps per 0.1-s step) matches a fine-step reference as well as
            0.02 does; 0.05 diverges under full-scale random inputs (measurements in
            ``docs/benchmarks.md``).
        rate_limit: Input rate bound [N/s] (and [N m/s]); ``inf`` for none.
        sigma_min: Smallest allowed actuation index det(B B^T).
        obstacle_margin: Clearance added to the obstacle radius [m].
        reset_margin: Every barrier must exceed this at the start state (resampled
            otherwise).
        terminate_on_violation: End the episode when any barrier h < 0.
        max_joint_angle: Valid domain: |theta_i| <= this [rad].
        max_speed: Valid domain: every entry of zeta at most this [m/s, rad/s].
        max_distance: Valid domain: base within this distance of its start [m].
        current: Ocean current acting on the plant: ``None`` (still water), a
            3-vector [m/s] in the NWU world frame, or a
            :class:`~aiauv_gym.model.current.CurrentModel` (copied per env).
        plant_params: :class:`~aiauv_gym.model.VehicleParams` of the simulated plant
            (model mismatch); ``env.model``, the nominal model, keeps the defaults.
        observation_noise: Sensor noise on the state, from which the observation is
            then computed: an :class:`~aiauv_gym.envs.ocean.ObservationNoise` (std,
            bias, delay, extra ``observation_std``) or its std alone (a scalar for
            every state entry, a (29,) array, or a dict by block of
            :func:`~aiauv_gym.envs.ocean.state_structure`).
        randomization: Per-episode draws of current, mismatch and noise level:
            ``None``, a name (``"ocean"``, ``"ocean:eval"``, ...), a dict, a JSON path or
            a :class:`~aiauv_gym.envs.ocean.DomainRandomization`.
        feedback: ``"true"`` or ``"estimated"``: which state :attr:`feedback_state`
            and :attr:`feedback_context` (what a filter or controller should use) give.
        cost_type: ``"indicator"`` (``info["cost"]`` = 1 when a barrier is violated)
            or ``"graded"`` (the sum of max(0, -h_k) over the barriers).
        action_mode: What the action means, one of :data:`ACTION_MODES`
            (:mod:`aiauv_gym.envs.actions`): ``"task"`` (default; end-effector
            set-point offsets tracked by the CLF-ECBF QP controller), ``"inputs"``
            (thruster forces and joint torques), ``"input_rates"`` (their changes)
            or ``"task_rates"`` (the rate of a persistent end-effector set-point).
        task_position_step: ``"task"`` mode: set-point offset at ``a = 1`` [m]
            (default 0.1); ``"task_rates"``: set-point move per step at ``a = 1`` [m]
            (default 0.01).
        task_attitude_step: The same for the attitude [rad] (defaults 0.2, 0.02).
        task_barriers: Task modes: the QP holds the env's barriers.
        task_leash: ``"task_rates"``: largest distance [m] and angle [rad] of the
            set-point from the end-effector.
        correction_penalty: Task modes with barriers: weight of the reward term
            ``qp_correction = -w ||(u - u_nom) / u_max||^2``.
        observation_blocks: Names of the observation blocks to keep, in the order of
            :attr:`observation_structure` (``None``: all). The reward and the safety
            never depend on the observation; a smaller observation helps learning
            (``docs/results.md``).
        safety: The keywords ``sigma_min`` ... ``cost_type`` as one
            :class:`~aiauv_gym.envs.config.SafetyConfig` (or dict); the flat keywords
            stay accepted (:mod:`aiauv_gym.envs.config`).
        domain: ``max_joint_angle``, ``max_speed``, ``max_distance`` as a
            :class:`~aiauv_gym.envs.config.DomainConfig`.
        task_mode: ``task_position_step`` ... ``correction_penalty`` as a
            :class:`~aiauv_gym.envs.config.TaskModeConfig`.
        ocean: ``current`` ... ``feedback`` as an
            :class:`~aiauv_gym.envs.config.OceanConfig`.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}
    N_OBSTACLES = 1
    """Number of spherical obstacles in every episode (one barrier each)."""

    def __init__(
        self,
        render_mode: str | None = None,
        dt: float = 0.1,
        max_substep: float = 0.025,
        rate_limit: float = 50.0,
        sigma_min: float = 0.1,
        obstacle_margin: float = 0.02,
        reset_margin: float = 0.02,
        terminate_on_violation: bool = False,
        max_joint_angle: float = 2.0,
        max_speed: float = 20.0,
        max_distance: float = 20.0,
        current: Any = None,
        plant_params: Any = None,
        observation_noise: Any = None,
        randomization: Any = None,
        feedback: str = "true",
        cost_type: str = "indicator",
        action_mode: str = "task",
        task_position_step: float | None = None,
        task_attitude_step: float | None = None,
        task_barriers: bool = True,
        task_leash: tuple[float, float] = (0.1, 0.2),
        correction_penalty: float = 0.1,
        observation_blocks: Sequence[str] | None = None,
        safety: SafetyConfig | Mapping[str, Any] | None = None,
        domain: DomainConfig | Mapping[str, Any] | None = None,
        task_mode: TaskModeConfig | Mapping[str, Any] | None = None,
        ocean: OceanConfig | Mapping[str, Any] | None = None,
    ) -> None:
        kw = resolve_keywords(AIAUVBaseEnv.__init__, locals(), BASE_GROUPS)
        self._init_kwargs = kw
        sigma_min, obstacle_margin = kw["sigma_min"], kw["obstacle_margin"]
        reset_margin, terminate_on_violation = kw["reset_margin"], kw["terminate_on_violation"]
        cost_type = kw["cost_type"]
        max_joint_angle, max_speed = kw["max_joint_angle"], kw["max_speed"]
        max_distance = kw["max_distance"]
        task_position_step, task_attitude_step = kw["task_position_step"], kw["task_attitude_step"]
        task_barriers, task_leash = kw["task_barriers"], kw["task_leash"]
        correction_penalty = kw["correction_penalty"]
        current, plant_params = kw["current"], kw["plant_params"]
        observation_noise, randomization = kw["observation_noise"], kw["randomization"]
        feedback = kw["feedback"]
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigurationError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigurationError(f"dt must be positive and finite, got {dt}")
        if not rate_limit > 0:
            raise ConfigurationError(f"rate_limit must be positive (inf allowed), got {rate_limit}")
        self.render_mode = render_mode
        self.dt = float(dt)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.model = AIAUV(max_substep=max_substep)
        self.n_inputs = self.model.n_inputs
        self.input_limit = float(self.model.params.input_limit)
        self.rate_limit = float(rate_limit)
        self.du_max = self.rate_limit * self.dt
        self.sigma_min = float(sigma_min)
        self.obstacle_margin = float(obstacle_margin)
        self.reset_margin = float(reset_margin)
        self.terminate_on_violation = bool(terminate_on_violation)
        self.max_joint_angle = float(max_joint_angle)
        self.max_speed = float(max_speed)
        self.max_distance = float(max_distance)
        # observation scale of each barrier value: obstacle [m], actuation index, joints [rad]
        n_j = self.model.n_joints
        self._barrier_scale = np.array([0.5] * self.N_OBSTACLES + [0.2] + [0.5] * (2 * n_j))
        self._plant_spec = PlantSpec.of(self.model, self.dt, self.rate_limit, self.sigma_min)
        self._box = self._plant_spec.box
        # the safe set without obstacles; each episode's is this with its obstacles
        self._safe_set_template = SafeSet(
            self.model, (), self.obstacle_margin, self.sigma_min, self.model.params.joint_limits
        )
        if action_mode not in ACTION_MODES:
            raise ConfigurationError(
                f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}"
            )
        self.action_mode = action_mode
        self.correction_penalty = _check_weight(correction_penalty, "correction_penalty")
        self._actions = make_action_interface(
            self, action_mode, task_position_step, task_attitude_step, task_barriers, task_leash
        )
        self.action_space = self._actions.space
        self._next_input: np.ndarray | None = None
        self._steps = 0
        full = {**self._observation_structure(), **self._actions.observation_blocks()}
        self._full_structure = full
        self._observation_index = None
        if observation_blocks is not None:
            names = list(observation_blocks)
            unknown = [n for n in names if n not in full]
            if unknown or not names:
                raise ConfigurationError(
                    f"observation_blocks {unknown or names} are not blocks of this env's "
                    f"observation; choose from {list(full)}"
                )
            keep, start = [], 0
            for name, size in full.items():
                if name in names:
                    keep.extend(range(start, start + size))
                start += size
            self._observation_index = np.array(keep)
            full = {name: size for name, size in full.items() if name in names}
        self.observation_structure = full
        bound = self._observation_bound()
        self.observation_space = spaces.Box(-bound, bound, dtype=np.float32)
        if cost_type not in COST_TYPES:
            raise ConfigurationError(f"cost_type must be one of {COST_TYPES}, got {cost_type!r}")
        self.cost_type = cost_type
        self._ocean = OceanConditions(
            self.model,
            self._full_structure,
            current=current,
            plant_params=plant_params,
            observation_noise=observation_noise,
            randomization=randomization,
            feedback=feedback,
        )
        self._renderer = None
        self._est_ctx: ControlContext | None = None
        self._set_episode(self._default_episode())

    @property
    def config(self) -> dict[str, Any]:
        """The env's keyword groups with their effective values (:mod:`~aiauv_gym.envs.config`)."""
        return groups_of(self._init_kwargs, BASE_GROUPS)

    # ------------------------------------------------------------- layout
    def _observation_structure(self) -> dict[str, int]:
        n = self.model.n_joints
        return {
            "gravity_direction": 3,
            "joint_angles": n,
            "base_linear_velocity": 3,
            "base_angular_velocity": 3,
            "joint_velocities": n,
            "ee_position_error": 3,
            "ee_attitude_error": 3,
            "obstacle_relative_position": 3 * self.N_OBSTACLES,
            "base_position_error": 3,
            "barrier_values": self.N_OBSTACLES + 1 + 2 * n,
            "previous_input": self.n_inputs,
        }

    def _observation_bound(self) -> np.ndarray:
        """Symmetric bound of every observation entry; observations are clipped to it."""
        far = self.max_distance + 10.0
        per_block = {
            "joint_angles": self.max_joint_angle,
            "base_linear_velocity": self.max_speed,
            "base_angular_velocity": self.max_speed,
            "joint_velocities": self.max_speed,
            "ee_position_error": far,
            "obstacle_relative_position": far,
            "base_position_error": far,
            "setpoint_position_error": far,
            "setpoint_attitude_error": math.pi,
        }
        return np.concatenate(
            [
                np.full(size, per_block.get(name, 1.0), dtype=np.float32)
                for name, size in self.observation_structure.items()
            ]
        )

    def _default_episode(self) -> EpisodeSpec:
        x = self.model.initial_state(theta=THETA0)
        target = self._ee_pose(x)
        return EpisodeSpec(x, target, [(target.position + np.array([0.0, 0.0, 1.0]), 0.2)])

    # ---------------------------------------------------------- properties
    @property
    def state(self) -> np.ndarray:
        """Full state x (layout of :mod:`aiauv_gym.model.vehicle`), a copy. Shape (29,)."""
        return self._x.copy()

    @property
    def obstacles(self) -> list[tuple[np.ndarray, float]]:
        """Spheres (centre [m], radius [m]) in the world frame."""
        return [(c.copy(), r) for c, r in self._obstacles]

    @property
    def target(self) -> TargetPose:
        """End-effector target pose."""
        return TargetPose(self._target.position.copy(), self._target.quaternion.copy())

    @property
    def safe_set(self) -> SafeSet:
        """This episode's safe set (:class:`~aiauv_gym.control.safe_set.SafeSet`).

        The barriers, their canonical order and kinds, margins by kind and the compiled
        kernels' arguments; the task QP, the safety filter and its certificate build
        their barriers from it.
        """
        return self._safe_set

    @property
    def plant_spec(self) -> PlantSpec:
        """The nominal plant, frozen (:class:`~aiauv_gym.control.plant.PlantSpec`).

        Period, substeps, scheme, packed model parameters, input and rate box,
        actuation bound, joint limits, end-effector offset: what the safety filter,
        its certificate and the action interfaces read.
        """
        return self._plant_spec

    @property
    def box(self) -> InputBox:
        """The input and rate box (:class:`~aiauv_gym.control.safe_set.InputBox`)."""
        return self._box

    @property
    def barriers(self) -> list[Barrier]:
        """The safety barriers: one per obstacle, actuation index, joint limits."""
        return self._barriers

    @property
    def barrier_names(self) -> list[str]:
        """Names of every scalar barrier, in the order of ``info["barriers"]``."""
        return self._safe_set.names

    @property
    def barrier_values(self) -> dict[str, float]:
        """Every barrier value h at the current state, by name."""
        return self._barrier_dict()

    @property
    def context(self) -> ControlContext:
        """Model and end-effector quantities at the current state (shared with the filter)."""
        return self._ctx

    @property
    def last_input(self) -> np.ndarray:
        """Input applied at the previous step (the rate bound's anchor) [N, N m]. Shape (15,)."""
        return self._u_prev.copy()

    @property
    def time(self) -> float:
        """Time since reset [s]."""
        return self._t

    # ------------------------------------- plant, current, noise (envs/ocean.py)
    @property
    def plant(self) -> AIAUV:
        """The model the env steps; the very :attr:`model` unless current or mismatch is on."""
        return self._ocean.plant

    @property
    def ocean(self) -> OceanConditions:
        """Current, plant, noise and randomisation of this env (and this episode's draws)."""
        return self._ocean

    @property
    def current_velocity(self) -> np.ndarray:
        """Ocean current acting on the plant now, NWU world frame [m/s]. Shape (3,)."""
        return self._ocean.current_velocity

    @property
    def estimated_state(self) -> np.ndarray:
        """The state as the noisy sensors see it, x_hat. Shape (29,).

        The delayed true state plus bias and noise that the last observation was
        computed from (:class:`~aiauv_gym.envs.ocean.ObservationNoise`), quaternion
        normalised; :attr:`state` without observation noise.
        """
        return self._ocean.estimated_state(self._x)

    @property
    def feedback_state(self) -> np.ndarray:
        """The state a filter or controller should use. Shape (29,).

        :attr:`state`, or :attr:`estimated_state` with ``feedback="estimated"``.
        """
        if self._ocean.feedback == "estimated" and self._ocean.noisy:
            return self.estimated_state
        return self._x.copy()

    @property
    def feedback_context(self) -> ControlContext:
        """:attr:`context` at :attr:`feedback_state` (the nominal model's quantities)."""
        if self._ocean.feedback == "estimated" and self._ocean.noisy and self._est_ctx is not None:
            return self._est_ctx
        return self._ctx

    @property
    def step_count(self) -> int:
        """Steps since reset."""
        return self._steps

    # --------------------------------------------------------------- reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode.

        Args:
            seed: Seeds ``self.np_random`` (same seed, same episode, bit for bit).
            options: Optional overrides: ``"target"`` (a :class:`TargetPose`, a
                ``(position, quaternion)`` pair or a position alone, keeping the
                sampled attitude), ``"obstacles"`` (list of ``(centre, radius)``),
                ``"state"`` (a full start state).

        Raises:
            ConfigurationError: If the (given) start state violates a barrier.
        """
        super().reset(seed=seed)
        self._ocean.reset(seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"target", "obstacles", "state"}
        if unknown:
            raise ConfigurationError(
                f"unknown reset options {sorted(unknown)}; use target, obstacles, state"
            )
        spec, ctx, safe_set, values = self._sample_valid_episode(options)
        self._set_episode(spec, ctx, safe_set, values)
        self._actions.reset()
        self._on_reset()
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info_reset()

    def _sample_valid_episode(self, options: dict[str, Any]):
        """A start (spec; its context, safe set, barrier values): every barrier > reset_margin."""
        for _ in range(200):
            spec = self._apply_options(self._sample_episode(), options)
            ctx, safe_set, values = self._values_at(spec)
            if values.min() > self.reset_margin:
                return spec, ctx, safe_set, values
            if "state" in options:
                break
        names = safe_set.names
        bad = {n: float(v) for n, v in zip(names, values, strict=True) if v <= self.reset_margin}
        raise ConfigurationError(
            f"no start state with every barrier > reset_margin={self.reset_margin}; violated: {bad}"
        )

    def _apply_options(self, spec: EpisodeSpec, options: dict[str, Any]) -> EpisodeSpec:
        if "state" in options:
            spec = spec._replace(state=self.model.check_state(options["state"]))
        if "obstacles" in options:
            spec = spec._replace(obstacles=self._parse_obstacles(options["obstacles"]))
        if "target" in options:
            spec = spec._replace(target=self._parse_target(options["target"], spec.target))
        return spec

    def _parse_obstacles(self, obstacles: Any) -> list[tuple[np.ndarray, float]]:
        out = []
        for item in obstacles:
            centre, radius = item
            if not float(radius) > 0:
                raise ConfigurationError(f"obstacle radius must be positive, got {radius}")
            out.append((as_vector(centre, 3, "obstacle centre"), float(radius)))
        if len(out) != self.N_OBSTACLES:
            raise ConfigurationError(
                f"this env holds exactly {self.N_OBSTACLES} obstacle(s), got {len(out)}"
            )
        return out

    @staticmethod
    def _parse_target(target: Any, default: TargetPose) -> TargetPose:
        arr = np.asarray(target, dtype=object) if not isinstance(target, TargetPose) else None
        if isinstance(target, TargetPose) or (arr is not None and arr.shape == (2,)):
            pos, quat = target
            quat = as_vector(quat, 4, "target quaternion")
            norm = float(np.linalg.norm(quat))
            if norm < 1e-9:
                raise NonFiniteError("target quaternion is zero")
            return TargetPose(as_vector(pos, 3, "target position"), quat / norm)
        return TargetPose(as_vector(target, 3, "target position"), default.quaternion.copy())

    def _values_at(self, spec: EpisodeSpec):
        """(context, safe set, barrier values) at the spec's start state."""
        ctx = build_context(self.model, spec.state, 0.0)
        safe_set = self._safe_set_template.with_obstacles(spec.obstacles)
        return ctx, safe_set, safe_set.values(ctx)

    def _set_episode(
        self,
        spec: EpisodeSpec,
        ctx=None,
        safe_set: SafeSet | None = None,
        values: np.ndarray | None = None,
    ) -> None:
        """Install an episode; ``ctx``, ``safe_set`` and its barrier values at the start if known.

        ``values`` must be ``safe_set.values(ctx)`` (:meth:`_values_at`): the same
        barriers at the same context, so not evaluated again.
        """
        self._x = spec.state.copy()
        self._target = spec.target
        self._obstacles = [(np.asarray(c, dtype=float).copy(), float(r)) for c, r in spec.obstacles]
        if safe_set is None:
            safe_set = self._safe_set_template.with_obstacles(self._obstacles)
        self._safe_set = safe_set
        self._barriers = safe_set.barriers()
        self._u_prev = np.zeros(self.n_inputs)
        self._next_input: np.ndarray | None = None
        self._healthy = True
        self._t = 0.0
        self._steps = 0
        self._start_position = self._x[:3].copy()
        self._est_ctx = None
        self._update_context(ctx, None if ctx is None else values)

    def _update_context(
        self, ctx: ControlContext | None = None, h: np.ndarray | None = None
    ) -> None:
        """The context at the state (``ctx`` if given) and its measures (``h`` if given)."""
        self._ctx = build_context(self.model, self._x, self._t) if ctx is None else ctx
        if h is None:
            self._h, self._pos_err, self._att_err = self._measures(self._ctx)
        else:
            self._h, (self._pos_err, self._att_err) = h, self._errors(self._ctx)

    def _measures(self, ctx: ControlContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Barrier values, EE position error p_e - p_d [m] and attitude error at ``ctx``."""
        h = np.concatenate([b.values(ctx) for b in self._barriers])
        return (h, *self._errors(ctx))

    def _errors(self, ctx: ControlContext) -> tuple[np.ndarray, np.ndarray]:
        """EE position error p_e - p_d [m] and attitude error at ``ctx``."""
        pos_err = ctx.ee_position - self._target.position
        return pos_err, attitude_error(self._target.quaternion, ctx.ee_rotation)

    # ---------------------------------------------------------------- step
    def scale_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Commanded and applied input for an action, without stepping.

        The one place where an action becomes an input, for every ``action_mode``
        (:mod:`aiauv_gym.envs.actions`).

        Returns:
            ``(u_cmd, u)``: the commanded input and the input :meth:`step` applies,
            inside the input and rate box around :attr:`last_input` [N, N m]. Shapes (15,).
        """
        return self._actions.scale(action)

    def input_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` of the input and rate box around :attr:`last_input` [N, N m]."""
        return self._box.bounds(self._u_prev)

    def set_next_input(self, u: np.ndarray) -> None:
        """Make the next :meth:`step` apply exactly ``u`` instead of its action's input.

        For a safety layer (:class:`~aiauv_gym.wrappers.SafetyFilter`) that has checked
        ``u`` itself: the env applies it bit for bit (no rescaling round trip) and then
        forgets it. ``info["commanded_input"]`` still reports the action's input.

        Args:
            u: Input [N, N m], inside :meth:`input_box`. Shape (15,).

        Raises:
            InputShapeError, NonFiniteError: For a wrong shape or NaN.
            ConfigurationError: If ``u`` leaves the input and rate box.
        """
        u = as_vector(u, self.n_inputs, "next input")
        lo, hi = self.input_box()
        if np.any(u < lo) or np.any(u > hi):
            excess = float(np.max(np.maximum(lo - u, u - hi)))
            raise ConfigurationError(f"set_next_input: u leaves the input and rate box by {excess}")
        self._next_input = u.copy()

    def step(self, action: np.ndarray):
        """Apply one control period of ``scale_action(action)[1]`` (or the set next input)."""
        u_cmd, u = self.scale_action(action)
        override = self._next_input
        if override is not None:
            u, self._next_input = override, None
        u_before = self._u_prev
        x_before = self._x
        diverged = False
        try:
            self._x = self._ocean.plant.step(self._disturb(self._x), u, self.dt)
        except NonFiniteError:
            diverged = True
            self._x = x_before
        self._t += self.dt
        self._steps += 1
        self._u_prev = u
        self._ocean.advance(self.dt)
        self._update_context()
        out_of_domain = diverged or not self._in_domain()
        self._healthy = not out_of_domain
        violated = bool(np.min(self._h) < 0.0)
        terminated = out_of_domain or (self.terminate_on_violation and violated)
        terms = self._reward_terms(u, u - u_before, terminated)
        if self.action_mode in ("task", "task_rates"):
            terms["qp_correction"] = -self.correction_penalty * self._actions.correction_cost()
        reward = float(sum(terms.values()))
        info = self._info(terms)
        info.update(self._actions.info())
        info.update(
            commanded_input=u_cmd,
            applied_input=u.copy(),
            input_clipped=override is None and self._actions.clipped(u_cmd, u),
            out_of_domain=out_of_domain,
            diverged=diverged,
        )
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, False, info

    def _in_domain(self) -> bool:
        n_c = self.model.n_config
        return bool(
            np.all(np.abs(self._x[7:n_c]) <= self.max_joint_angle)
            and np.all(np.abs(self._x[n_c:]) <= self.max_speed)
            and vecops.norm(self._x[:3] - self._start_position) <= self.max_distance
        )

    # ------------------------------------------------------ sampling tools
    def _sample_start_state(self, joint_noise: float, yaw_range: float) -> np.ndarray:
        """Base at the origin with a random yaw, joints near :data:`THETA0`, at rest."""
        rng = self.np_random
        yaw = rng.uniform(-yaw_range, yaw_range)
        n = self.model.n_joints
        theta = THETA0 + rng.uniform(-joint_noise, joint_noise, n)
        # the layout of AIAUV.initial_state(q=..., theta=...), assembled in place
        x = np.zeros(self.model.n_state)
        x[3] = np.cos(yaw / 2.0)
        x[6] = np.sin(yaw / 2.0)
        x[7 : 7 + n] = theta
        return x

    def _ee_pose(self, x: np.ndarray) -> TargetPose:
        # x is the env's own finite state: the pose without AIAUV's argument checks
        pose = self.model._end_effector_pose(x[: self.model.n_config])
        return TargetPose(pose[:3, 3].copy(), rot_to_quat(pose[:3, :3]))

    def _random_unit(self) -> np.ndarray:
        v = self.np_random.normal(size=3)
        return v / max(math.sqrt(v.dot(v)), 1e-12)  # np.linalg.norm's arithmetic

    def _rotate(self, quat: np.ndarray, max_angle: float) -> np.ndarray:
        """``quat`` turned by a random angle in [0, max_angle] about a random axis."""
        angle = self.np_random.uniform(0.0, max_angle)
        axis = self._random_unit()
        dq = np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])
        out = quat_multiply(dq, quat)
        return out / math.sqrt(out.dot(out))  # np.linalg.norm's arithmetic

    # --------------------------------------------------------- task hooks
    def _sample_episode(self) -> EpisodeSpec:
        """Draw a start state, target and obstacles with ``self.np_random``."""
        raise NotImplementedError

    def _reward_terms(self, u: np.ndarray, du: np.ndarray, terminated: bool) -> dict[str, float]:
        """Named reward terms after a step (``terminated``: the episode ends here)."""
        raise NotImplementedError

    def _on_reset(self) -> None:
        """Per-task reset bookkeeping (after the episode is set)."""

    @property
    def disturbance_margins(self) -> dict[str, float]:
        """Barrier margins per kind that cover this env's known disturbance; none here."""
        return {}

    def _disturb(self, x: np.ndarray) -> np.ndarray:
        """Disturbance applied to the state before a step; none by default."""
        return x

    def _success(self) -> bool:
        return False

    # -------------------------------------------------------- observation
    def _observation(self) -> np.ndarray:
        """The observation at the true state, or at the sensed estimate under noise."""
        if self._ocean.noisy:
            x_hat = self._ocean.sense(self._x)
            self._est_ctx = build_context(self.model, x_hat, self._t)
            obs = self._ocean.perturb(
                self._observation_at(self._est_ctx, *self._measures(self._est_ctx))
            )
        else:
            obs = self._observation_at(self._ctx, self._h, self._pos_err, self._att_err)
        if self._observation_index is not None:
            obs = obs[self._observation_index]
        obs = obs.astype(np.float32)
        space = self.observation_space
        return np.minimum(np.maximum(obs, space.low), space.high)

    def _observation_at(
        self, ctx: ControlContext, h: np.ndarray, pos_err: np.ndarray, att_err: np.ndarray
    ) -> np.ndarray:
        """The float64 observation (not clipped) at the state ``ctx.x``.

        Args:
            ctx: Context at the state (true or estimated).
            h: Barrier values at ``ctx`` (:meth:`_measures`).
            pos_err: End-effector position error p_e - p_d at ``ctx`` [m]. Shape (3,).
            att_err: End-effector attitude error at ``ctx``. Shape (3,).
        """
        x, n_c = ctx.x, self.model.n_config
        r_b = ctx.base_rotation  # base -> world; rt_times(r_b, v) = R^T v in the base frame
        rt = vecops.rt_times
        return np.concatenate(
            [
                -r_b[2, :],  # gravity direction (world -z) in the base frame
                x[7:n_c],
                x[n_c:],
                rt(r_b, pos_err),
                rt(r_b, -att_err),
                *[rt(r_b, c - ctx.ee_position) for c, _ in self._obstacles],
                rt(r_b, x[:3] - self._start_position),
                np.tanh(h / self._barrier_scale),
                self._u_prev / self.input_limit,
                self._actions.observation(ctx),
            ]
        )

    def _barrier_dict(self) -> dict[str, float]:
        return dict(zip(self.barrier_names, map(float, self._h), strict=True))

    def _info_reset(self) -> dict[str, Any]:
        h_min = float(self._h.min())
        violation = 0.0 if h_min >= 0.0 else float(np.maximum(-self._h, 0.0).sum())
        info = {
            "cost": violation if self.cost_type == "graded" else float(h_min < 0.0),
            "violation": violation,
            "barriers": self._barrier_dict(),
            "min_barrier": h_min,
            "ee_position_error": vecops.norm(self._pos_err),
            "ee_attitude_error": vecops.norm(self._att_err),
            "is_success": self._success(),
        }
        if self._ocean.active:
            info.update(self._ocean.info())
        return info

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        info = self._info_reset()
        info.update({f"reward_{k}": v for k, v in terms.items()})
        info["reward_terms"] = dict(terms)
        return info

    # ------------------------------------------------------------- render
    def render(self) -> np.ndarray | None:
        """Draw top and side views (matplotlib, headless for ``"rgb_array"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make")
            return None
        if self._renderer is None:
            from aiauv_gym.envs.rendering import Renderer

            self._renderer = Renderer(human=self.render_mode == "human")
        frame = self._renderer.draw(
            self.model.link_poses(self._x[: self.model.n_config]),
            self._ctx.ee_position,
            self._target.position,
            self._obstacles,
            self._t,
        )
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Close the figure, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
