"""A native batched vector env: N vehicles stepped in one compiled call.

``gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", ...)`` (or
:func:`make_vector_env`) returns an :class:`AIAUVVectorEnv`, a
:class:`gymnasium.vector.VectorEnv` that steps all N vehicles with one
``numba.prange`` kernel (action scaling, input and rate box, the RK4 substeps with
each vehicle's plant and current) and a second (barriers, domain, termination,
reward terms, observation), instead of N Python ``step`` calls.

Bit for bit: vehicle i reset with seed ``s + i`` follows the single env
``gym.make(env_id, **kwargs)`` reset with that seed, under the same actions:
states, observations, rewards, terminations, truncations and infos (cost, barriers,
reward terms, ...) are equal (``tests/test_vector_env.py``), and the infos have the
structure Gymnasium's ``SyncVectorEnv`` gives. How:

* each vehicle keeps a real single env (no wrappers); resets are that env's own
  ``reset`` (Python, rare), so every draw (start, target, obstacle, randomised
  current, plant mismatch, noise level) comes from the single env's generators;
* the step is the compiled kernels, which repeat the single env's floating-point
  operations in its order with the same compiled model functions;
* what is random per step stays with the single env's generators, in Python, per
  vehicle and in the single env's order: the station-keeping kicks
  (``env._disturb``), a Gauss-Markov current (``env.ocean.advance``) and the
  observation noise (``env.ocean.sense``, ``perturb``). These cost some
  microseconds per vehicle; still water, constant currents and a fixed or
  randomised plant cost nothing extra.

Supported: both ids, every ``action_mode`` and every other env argument but
``render_mode``, and Gymnasium's three autoreset modes. In the task modes (``"task"``,
``"task_rates"``) each vehicle's single env is kept at the batched state and its own
task interface chooses the input (set-point, CLF-ECBF QP through DAQP, fallback
ladder, ``info["task"]``), in Python per vehicle; the kernels integrate and measure.
That QP path is most of a task-mode step, so the task modes gain little from batching
(``docs/benchmarks.md``); with observation noise they raise
:class:`~aiauv_gym.errors.ConfigurationError` (use ``vectorization_mode="sync"``). The time limit
(``max_episode_steps``, 600 by default) and the ``EpisodeCost`` entries
(``cumulative_cost``, ``episode_cost``) of the registered ids are built in.

Threads: ``NUMBA_NUM_THREADS`` (or ``numba.set_num_threads``) sets how many cores the
kernels use. Importing this module sets ``OMP_WAIT_POLICY=PASSIVE`` unless it is set
(spinning OpenMP threads slow everything down on shared cores).
"""

from __future__ import annotations

import copy
import importlib
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from aiauv_gym.envs import _vector_kernels as kern
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import integrators as integ

# OpenMP threads that spin while waiting (GNU OpenMP's default) starve the others when
# the cores are shared (a learner's torch threads, other processes): 2 threads on 2
# busy cores stepped 8 vehicles 14x slower than 1 thread (docs/benchmarks.md).
# Passive waiting, unless the user chose a policy; read when numba's OpenMP
# threading layer starts, at the first batched step.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

BATCHED_ACTION_MODES = ("inputs", "input_rates", "task", "task_rates")
"""Action modes the native vector env serves."""
TASK_ACTION_MODES = ("task", "task_rates")
"""Modes whose inputs each vehicle's own task interface (its QP, in Python) chooses."""

_REACH_TERMS = ("position", "precision", "attitude", "progress", "effort", "rate", "success")
_KEEP_TERMS = ("position", "precision", "attitude", "progress", "effort", "rate", "base", "success")


def _entry_class(env_id: str) -> type:
    from aiauv_gym.registration import ENV_IDS

    if env_id not in ENV_IDS:
        raise ConfigurationError(f"unknown env id {env_id!r}; the ids are {list(ENV_IDS)}")
    module, name = ENV_IDS[env_id].split(":")
    return getattr(importlib.import_module(module), name)


class AIAUVVectorEnv(VectorEnv):
    """N AIAUV vehicles of one env id, stepped together (see the module docstring).

    Args:
        env_id: ``"aiauv_gym/AIAUVReach-v1"`` or ``"aiauv_gym/AIAUVStationKeeping-v1"``.
        num_envs: Number of vehicles N >= 1.
        max_episode_steps: Truncation after this many steps (the registration's 600);
            ``None`` or ``-1`` for none.
        autoreset_mode: Gymnasium's :class:`~gymnasium.vector.AutoresetMode` (or its
            value): ``"NextStep"`` (default), ``"SameStep"`` (``infos["final_obs"]``
            and ``infos["final_info"]`` carry an ended episode's last step) or
            ``"Disabled"`` (reset ended vehicles with ``options={"reset_mask": m}``).
        **kwargs: The single env's arguments, the same for every vehicle.

    Raises:
        ConfigurationError: For a render mode, a task action mode with observation
            noise, N < 1 or a bad autoreset mode (and whatever the single env raises
            for its arguments).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        env_id: str,
        num_envs: int = 1,
        max_episode_steps: int | None = 600,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        if int(num_envs) != num_envs or num_envs < 1:
            raise ConfigurationError(f"num_envs must be an integer >= 1, got {num_envs}")
        mode = kwargs.get("action_mode", "task")
        if mode not in BATCHED_ACTION_MODES:
            raise ConfigurationError(
                f"the native vector env serves action_mode {BATCHED_ACTION_MODES}, got {mode!r}"
            )
        if kwargs.get("render_mode") is not None:
            raise ConfigurationError("the native vector env does not render; use 'sync'")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError as err:
            raise ConfigurationError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                f"got {autoreset_mode!r}"
            ) from err
        self.env_id = env_id
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps in (None, -1) else int(max_episode_steps)
        cls = _entry_class(env_id)
        if cls.N_OBSTACLES != 1:  # the kernels hold one obstacle per vehicle
            raise ConfigurationError(
                f"the native vector env steps the one-obstacle ids, not {env_id!r}; use "
                "gym.make_vec(..., vectorization_mode='sync') or 'async' for it"
            )
        self.envs = [cls(**copy.deepcopy(kwargs)) for _ in range(self.num_envs)]
        env = self.envs[0]
        if mode in TASK_ACTION_MODES and env.ocean.noisy:
            raise ConfigurationError(
                "the native vector env's task modes do not support observation noise yet "
                "(the set-point blocks and feedback='estimated' use the sensed state): use "
                "gym.make_vec(..., vectorization_mode='sync') for them"
            )
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.single_action_space = env.action_space
        self.single_observation_space = env.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._station = hasattr(env, "kick_probability")
        self._terms_names = _KEEP_TERMS if self._station else _REACH_TERMS
        self._setup_constants(env)
        self._allocate()

    # ----------------------------------------------------------- set-up
    def _setup_constants(self, env: Any) -> None:
        model = env.model
        self._task = env.action_mode in TASK_ACTION_MODES
        if self._task:
            self._mode = kern.MODE_GIVEN
        elif env.action_mode == "inputs":
            self._mode = kern.MODE_INPUTS
        else:
            self._mode = kern.MODE_INPUT_RATES
        self._n_actions = int(env.action_space.shape[0])
        self._n_task_obs = sum(env._actions.observation_blocks().values())
        self._correction_penalty = float(getattr(env, "correction_penalty", 0.0))
        self._n_state = model.n_state
        self._n_inputs = env.n_inputs
        self._dt = env.dt
        self._n_sub = model.substeps(env.dt)
        self._method = integ.INTEGRATORS.index(model.integrator)
        self._u_max = env.input_limit
        self._du_max = env.du_max
        self._pk = model._pk
        self._offset = model._ee_offset
        self._sigma_min = env.sigma_min
        self._limits = np.ascontiguousarray(model.params.joint_limits, dtype=np.float64)
        self._scale = np.ascontiguousarray(env._barrier_scale, dtype=np.float64)
        self._obs_index = env._observation_index
        self._low = env.observation_space.low
        self._high = env.observation_space.high
        self._barrier_names = list(env.barrier_names)
        rate_scale = min(env.du_max, 2.0 * env.input_limit)
        m = env.n_inputs
        cfg = [
            env.max_joint_angle,
            env.max_speed,
            env.max_distance,
            float(env.terminate_on_violation),
            env.w_position,
            env.position_scale,
            env.w_precision,
            env.precision_scale,
            env.w_attitude,
            env.attitude_scale,
            env.w_progress,
            env.progress_scale,
            env.progress_gamma,
            env.attitude_weight,
            env.w_effort,
            m * env.input_limit**2,
            env.w_rate,
            m * rate_scale**2,
            env.w_success,
            env.success_tolerance,
            env.attitude_tolerance,
            float(self._station),
            getattr(env, "w_base", 0.0),
            getattr(env, "base_scale", 1.0),
            getattr(env, "base_tolerance", 0.0),
            2.0,  # the precision term's exponent, a run-time value (see the kernel)
        ]
        self._cfg = np.array(cfg, dtype=np.float64)
        ocean = env.ocean
        self._noisy = ocean.noisy
        self._active = ocean.active
        self._graded = env.cost_type == "graded"
        # only station keeping disturbs (kicks drawn from env.np_random per step)
        self._disturbs = self._station

    def _allocate(self) -> None:
        n, ns, m = self.num_envs, self._n_state, self._n_inputs
        nb = len(self._barrier_names)
        self._x = np.zeros((n, ns))
        self._u_prev = np.zeros((n, m))
        self._u = np.zeros((n, m))
        self._u_cmd = np.zeros((n, m))
        self._clipped = np.zeros(n, dtype=np.bool_)
        self._status = np.zeros(n, dtype=np.int64)
        self._centres = np.zeros((n, 3))
        self._clearances = np.zeros(n)
        self._p_d = np.zeros((n, 3))
        self._q_d = np.zeros((n, 4))
        self._start = np.zeros((n, 3))
        self._phi = np.zeros(n)
        self._h = np.zeros((n, nb))
        self._pos_err = np.zeros((n, 3))
        self._att_err = np.zeros((n, 3))
        self._extra = np.zeros((n, 4))
        self._terms = np.zeros((n, len(self._terms_names)))
        self._reward = np.zeros(n)
        self._flags = np.zeros((n, 3), dtype=np.bool_)
        self._base_err = np.zeros(n)
        n_full = sum(self.envs[0]._full_structure.values())
        self._obs64 = np.zeros((n, n_full))
        self._obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)
        self._elapsed = np.zeros(n, dtype=np.int64)
        self._cum_cost = np.zeros(n)
        self._needs_reset = np.zeros(n, dtype=np.bool_)
        ws = dyn.make_workspace(self._pk)
        self._work = tuple(np.ascontiguousarray(np.stack([w] * n)) for w in ws)
        self._plant = tuple(np.ascontiguousarray(np.stack([p] * n)) for p in self._pk)
        self._current_fixed = np.ones(n, dtype=np.bool_)

    # ------------------------------------------------------------ views
    @property
    def state(self) -> np.ndarray:
        """Every vehicle's state x (layout of :mod:`aiauv_gym.model.vehicle`). Shape (N, 29)."""
        return self._x.copy()

    @property
    def last_input(self) -> np.ndarray:
        """Every vehicle's input of its previous step [N, N m]. Shape (N, 15)."""
        return self._u_prev.copy()

    @property
    def barrier_names(self) -> list[str]:
        """Names of the barrier values, in the order of ``infos["barriers"]``."""
        return list(self._barrier_names)

    @property
    def np_random_seed(self) -> tuple[int, ...]:
        """The seeds of the vehicles' generators (as ``SyncVectorEnv``)."""
        return tuple(env.np_random_seed for env in self.envs)

    # ------------------------------------------------------------ reset
    def _reset_one(self, i: int, seed: int | None, options: dict | None) -> tuple:
        env = self.envs[i]
        obs, info = env.reset(seed=seed, options=None if options is None else dict(options))
        self._x[i] = env._x
        self._u_prev[i] = env._u_prev
        centre, radius = env._obstacles[0]
        self._centres[i] = centre
        self._clearances[i] = radius + env.obstacle_margin
        self._p_d[i] = env._target.position
        self._q_d[i] = env._target.quaternion
        self._start[i] = env._start_position
        self._phi[i] = env._phi
        plant = env.ocean.plant
        for dst, src in zip(self._plant, plant._pk, strict=True):
            dst[i] = src
        current = env.ocean._current
        self._current_fixed[i] = current is None or type(current).__name__ == "ConstantCurrent"
        self._elapsed[i] = 0
        self._cum_cost[i] = 0.0
        self._needs_reset[i] = False
        self._obs[i] = obs
        return obs, info

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset vehicles: all, or those of ``options["reset_mask"]`` (bool (N,)).

        Args:
            seed: ``None``, an int ``s`` (vehicle i gets ``s + i``) or one seed per
                vehicle.
            options: The single env's reset options (the same for every vehicle),
                plus Gymnasium's ``"reset_mask"``.

        Returns:
            ``(observations, infos)`` in ``SyncVectorEnv``'s format.
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ConfigurationError(f"need {n} seeds, got {len(seeds)}")
        options = None if options is None else dict(options)
        mask = np.ones(n, dtype=np.bool_)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options.pop("reset_mask"))
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ConfigurationError(
                    f"options['reset_mask'] must be a bool array of shape ({n},) with a True"
                )
        items = [
            (int(i), self._reset_one(int(i), seeds[i], options)[1]) for i in np.flatnonzero(mask)
        ]
        return self._obs.copy(), self._add_infos({}, items)

    # ------------------------------------------------------------- step
    def _check_actions(self, actions: Any, what: str = "actions") -> np.ndarray:
        n = self.num_envs
        width = self._n_actions if what == "actions" else self._n_inputs
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (n, width):
            raise InputShapeError(f"{what} must have shape ({n}, {width}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise NonFiniteError(f"{what} contain NaN or infinite entries")
        return np.ascontiguousarray(a)

    def scale_actions(self, actions: Any) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's ``scale_action``: commanded and applied input, without stepping.

        Args:
            actions: One action per vehicle. Shape (N, 15).

        Returns:
            ``(u_cmd, u)`` [N, N m], ``u`` inside each vehicle's input and rate box
            around :attr:`last_input`, bit for bit the single env's. Shapes (N, 15).

        Raises:
            ConfigurationError: In a task mode (its inputs come from the task QPs).
        """
        self._require_input_mode("scale_actions")
        a = self._check_actions(actions)
        u_cmd, u = np.empty_like(a), np.empty_like(a)
        clipped = np.empty(self.num_envs, dtype=np.bool_)
        kern.scale_batch(self._mode, a, self._u_prev, self._u_max, self._du_max, u, u_cmd, clipped)
        return u_cmd, u

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every vehicle (see the module docstring for the autoreset modes)."""
        return self._step(self._check_actions(actions), None)

    def step_inputs(
        self, actions: Any, inputs: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every vehicle applying ``inputs`` instead of its action's input.

        The batched ``set_next_input`` + ``step`` of the single env (for a safety
        filter, :class:`~aiauv_gym.wrappers.VectorSafetyFilter`): the inputs are applied
        bit for bit, ``infos["commanded_input"]`` still reports the actions' inputs and
        ``infos["input_clipped"]`` is False.

        Args:
            actions: The actions proposed. Shape (N, 15).
            inputs: The inputs to apply [N, N m], inside each vehicle's input and rate
                box around :attr:`last_input`. Shape (N, 15).

        Raises:
            InputShapeError, NonFiniteError: For a wrong shape or NaN.
            ConfigurationError: If an input leaves its box, or in a task mode.
        """
        self._require_input_mode("step_inputs")
        a = self._check_actions(actions)
        u = self._check_actions(inputs, "inputs")
        up, du, um = self._u_prev, self._du_max, self._u_max
        lo = np.minimum(np.maximum(up - du, -um), um)
        hi = np.minimum(np.maximum(up + du, -um), um)
        if np.any(u < lo) or np.any(u > hi):
            excess = float(np.max(np.maximum(lo - u, u - hi)))
            raise ConfigurationError(
                f"step_inputs: inputs leave the input and rate box by {excess}"
            )
        return self._step(a, u)

    def _require_input_mode(self, what: str) -> None:
        if self._task:
            raise ConfigurationError(
                f"{what} needs action_mode 'inputs' or 'input_rates' (a task mode's "
                "inputs come from each vehicle's task QP)"
            )

    def _step(
        self, a: np.ndarray, inputs: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n = self.num_envs
        resetting = (
            self._needs_reset.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else None
        )
        if self.autoreset_mode == AutoresetMode.DISABLED and self._needs_reset.any():
            raise ConfigurationError(
                "autoreset_mode DISABLED: reset the ended vehicles "
                "(options={'reset_mask': ...}) before stepping them"
            )
        skip = resetting if resetting is not None else np.zeros(n, dtype=np.bool_)
        self._physics(a, skip, inputs)
        infos = self._step_infos(stepped=None if resetting is None else ~resetting)
        if self._task:
            infos = self._task_step_infos(infos, ~skip)
        rewards = self._reward.copy()
        terminated = self._flags[:, 0].copy()
        self._elapsed += 1
        if self.max_episode_steps is not None:
            truncated = self._elapsed >= self.max_episode_steps
        else:
            truncated = np.zeros(n, dtype=np.bool_)
        self._episode_cost_infos(infos, terminated | truncated)
        obs = self._obs
        obs[:] = self._observation()
        done = terminated | truncated
        if resetting is not None and resetting.any():
            rewards[resetting] = 0.0
            terminated[resetting] = False
            truncated[resetting] = False
            done[resetting] = False
            infos = _masked(infos, ~resetting)
            items = [
                (int(i), self._reset_one(int(i), None, None)[1]) for i in np.flatnonzero(resetting)
            ]
            infos = self._add_infos(infos, items)
            _prune(infos)
        if self.autoreset_mode == AutoresetMode.SAME_STEP and done.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i].copy()
            final_info = _masked(infos, done)
            infos = _masked(infos, ~done)
            items = [(int(i), self._reset_one(int(i), None, None)[1]) for i in np.flatnonzero(done)]
            infos = self._add_infos(infos, items)
            _prune(infos)
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        self._needs_reset = done.copy()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            self._needs_reset[:] = False
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _physics(self, a: np.ndarray, skip: np.ndarray, inputs: np.ndarray | None = None) -> None:
        """Kernels and the per-vehicle Python pieces (kicks, current, noise) of a step.

        ``skip``: vehicles about to be reset instead (NEXT_STEP autoreset): the kernels
        step them too (cheap; overwritten by the reset), but none of their generators
        is drawn from. ``inputs``: applied instead of the actions' inputs.
        """
        mode, drive = self._mode, a
        if inputs is not None:  # the commanded inputs of the actions, then apply `inputs`
            kern.scale_batch(
                mode,
                a,
                self._u_prev,
                self._u_max,
                self._du_max,
                self._u,
                self._u_cmd,
                self._clipped,
            )
            mode, drive = kern.MODE_APPLY, inputs
        x_before = self._x
        x_in = x_before
        if self._task:
            a = drive = self._task_inputs(a, skip)
        if self._disturbs:
            x_in = x_before.copy()
            for i in np.flatnonzero(~skip):
                x_in[i] = self.envs[i]._disturb(x_before[i])
        x_new = np.empty_like(x_before)
        kern.step_batch(
            mode,
            drive,
            x_before,
            x_in,
            self._u_prev,
            self._u_max,
            self._du_max,
            self._dt,
            self._n_sub,
            self._method,
            self._plant,
            self._work,
            x_new,
            self._u,
            self._u_cmd,
            self._clipped,
            self._status,
        )
        diverged = self._status == kern.STATUS_DIVERGED
        for i in np.flatnonzero(self._status == kern.STATUS_FALLBACK):
            diverged[i] = self._python_step(i, x_in[i], x_new)
        u_before = self._u_prev
        self._x = x_new
        self._u_prev = self._u.copy()
        if self._task:
            self._u_cmd[:] = self._task_u_cmd
            self._clipped[:] = self._task_clipped
        x_obs = x_new
        self._obs_noise = []
        if self._noisy or not self._current_fixed.all():
            x_obs = x_new.copy() if self._noisy else x_new
            noise = []
            python = ~skip if self._noisy else ~skip & ~self._current_fixed
            for i in np.flatnonzero(python):
                ocean = self.envs[i].ocean
                if not self._current_fixed[i]:
                    ocean.advance(self._dt)
                    self._plant[dyn.CURRENT][i] = ocean.plant._pk[dyn.CURRENT]
                if self._noisy:
                    x_obs[i] = ocean.sense(x_new[i])
                    obs_std = ocean._obs_std
                    if obs_std is not None:
                        noise.append((i, obs_std * ocean._rng.normal(size=obs_std.shape[0])))
            self._obs_noise = noise
        self._diverged = diverged
        kern.measure_batch(
            x_new,
            x_obs,
            not self._noisy,
            self._pk,
            self._offset,
            self._centres,
            self._clearances,
            self._sigma_min,
            self._limits,
            self._q_d,
            self._p_d,
            self._start,
            self._u_prev,
            u_before,
            self._u_max,
            self._scale,
            diverged,
            self._cfg,
            self._phi,
            self._h,
            self._extra,
            self._pos_err,
            self._att_err,
            self._terms,
            self._reward,
            self._flags,
            self._base_err,
            self._obs64,
        )
        if self._task:
            self._task_after_step(skip)

    # ------------------------------------------------------- task modes
    def _task_inputs(self, a: np.ndarray, skip: np.ndarray) -> np.ndarray:
        """The task modes' candidate inputs: each vehicle's own QP for its action.

        Maps (the vehicles' states, actions (N, 6), their set-point states) to the
        inputs (N, 15) the kernel integrates [N, N m]: vehicle i's single env (kept at
        the batched state, :meth:`_task_after_step`) runs its action interface's
        ``scale`` (set-point, CLF-ECBF QP through DAQP, fallback ladder, input box), so
        the input, ``info["task"]`` and the QP status are the single env's, bit for bit.
        Vehicles in ``skip`` (about to be reset) hold their last input.
        """
        u = self._u_prev.copy()
        self._task_u_cmd = u.copy()
        self._task_clipped = np.zeros(self.num_envs, dtype=np.bool_)
        for i in np.flatnonzero(~skip):
            actions = self.envs[i]._actions
            u_cmd, u_i = actions.scale(a[i])
            u[i] = u_i
            self._task_u_cmd[i] = u_cmd
            self._task_clipped[i] = actions.clipped(u_cmd, u_i)
        return u

    def _task_after_step(self, skip: np.ndarray) -> None:
        """Move the stepped vehicles' single envs to the new state; their task terms.

        Each single env gets the state, input, time and context its own ``step`` would
        leave (what its next ``scale`` reads); the reward gains ``qp_correction`` and
        the observation the interface's blocks (``task_rates``: set-point errors), as in
        the single env's ``step``.
        """
        n_obs = self._obs64.shape[1]
        self._task_terms = np.zeros(self.num_envs)
        self._task_infos: list[tuple[int, dict[str, Any]]] = []
        for i in np.flatnonzero(~skip):
            env = self.envs[i]
            env._x = self._x[i].copy()
            env._u_prev = self._u_prev[i].copy()
            env._t += self._dt
            env._steps += 1
            env._update_context()
            env._healthy = not self._flags[i, 1]
            actions = env._actions
            term = -self._correction_penalty * actions.correction_cost()
            self._task_terms[i] = term
            self._reward[i] = self._reward[i] + term
            if self._n_task_obs:
                self._obs64[i, n_obs - self._n_task_obs :] = actions.observation(env._ctx)
            self._task_infos.append((int(i), actions.info()))

    def _task_step_infos(self, infos: dict[str, Any], stepped: np.ndarray) -> dict[str, Any]:
        """Add ``reward_qp_correction`` and the interfaces' ``info["task"]`` entries."""
        infos["reward_qp_correction"] = np.where(stepped, self._task_terms, 0.0)
        infos["_reward_qp_correction"] = stepped.copy()
        infos["reward_terms"]["qp_correction"] = infos["reward_qp_correction"].copy()
        infos["reward_terms"]["_qp_correction"] = stepped.copy()
        for i, info in self._task_infos:
            infos = self._add_info(infos, info, i)
        return infos

    def _python_step(self, i: int, x_in: np.ndarray, x_new: np.ndarray) -> bool:
        """The model's own step for a vehicle whose kernel step hit a failed Cholesky."""
        pk = tuple(p[i] for p in self._plant)
        try:
            out = integ.integrate(x_in, self._u[i], self._dt, self._n_sub, self._method, pk)
        except np.linalg.LinAlgError:
            return True
        if not np.all(np.isfinite(out)):
            return True
        x_new[i] = out
        return False

    def _observation(self) -> np.ndarray:
        obs = self._obs64
        if self._noisy:
            obs = obs.copy()
            for i, noise in self._obs_noise:
                obs[i] = obs[i] + noise
        if self._obs_index is not None:
            obs = obs[:, self._obs_index]
        obs = obs.astype(np.float32)
        return np.minimum(np.maximum(obs, self._low), self._high)

    # ------------------------------------------------------------ infos
    def _step_infos(self, stepped: np.ndarray | None) -> dict[str, Any]:
        """The step infos of every vehicle as ``SyncVectorEnv`` batches them."""
        n = self.num_envs
        ones = np.ones(n, dtype=np.bool_) if stepped is None else stepped.copy()
        h_min = self._extra[:, 0].copy()
        violation = self._extra[:, 1].copy()
        if self._graded:
            cost = violation.copy()
        else:
            cost = (h_min < 0.0).astype(np.float64)
        barriers: dict[str, Any] = {}
        for k, name in enumerate(self._barrier_names):
            barriers[name] = self._h[:, k].copy()
            barriers["_" + name] = ones.copy()
        info: dict[str, Any] = {
            "cost": cost,
            "violation": violation,
            "barriers": barriers,
            "min_barrier": h_min,
            "ee_position_error": self._extra[:, 2].copy(),
            "ee_attitude_error": self._extra[:, 3].copy(),
            "is_success": self._flags[:, 2].copy(),
        }
        if self._active:
            info["current"] = self._plant[dyn.CURRENT].copy()
        terms = {}
        for k, name in enumerate(self._terms_names):
            info[f"reward_{name}"] = self._terms[:, k].copy()
            terms[name] = self._terms[:, k].copy()
            terms["_" + name] = ones.copy()
        info["reward_terms"] = terms
        info["commanded_input"] = self._u_cmd.copy()
        info["applied_input"] = self._u_prev.copy()
        info["input_clipped"] = self._clipped.copy()
        info["out_of_domain"] = self._flags[:, 1].copy()
        info["diverged"] = self._diverged.copy()
        out: dict[str, Any] = {}
        for key, value in info.items():
            out[key] = value
            out["_" + key] = ones.copy()
        if stepped is not None and not stepped.all():
            out = _masked(out, stepped)
        return out

    def _episode_cost_infos(self, infos: dict[str, Any], done: np.ndarray) -> None:
        """``EpisodeCost``'s ``cumulative_cost`` and ``episode_cost`` entries."""
        cost = np.where(infos["_cost"], infos["cost"], 0.0)
        self._cum_cost += cost
        mask = infos["_cost"].copy()
        infos["cumulative_cost"] = np.where(mask, self._cum_cost, 0.0)
        infos["_cumulative_cost"] = mask
        end = done & mask
        if end.any():
            infos["episode_cost"] = np.where(end, self._cum_cost, 0.0)
            infos["_episode_cost"] = end

    def _add_infos(self, infos: dict[str, Any], items: list[tuple[int, dict[str, Any]]]) -> dict:
        """``_add_info`` of every ``(vehicle, info)`` in ``items``, in order, key by key.

        The same dict as Gymnasium's ``_add_info`` called once per item (arrays typed by
        the first value, masks set); one pass per key instead of one per vehicle and
        key. Items whose keys differ, or a ``final_obs`` key, take ``_add_info`` itself.
        """
        if not items:
            return infos
        keys = list(items[0][1])
        if "final_obs" in keys or any(list(info) != keys for _, info in items[1:]):
            for i, info in items:
                infos = self._add_info(infos, info, i)
            return infos
        idx = [i for i, _ in items]
        for key in keys:
            values = [info[key] for _, info in items]
            nested = [isinstance(v, dict) for v in values]
            if any(nested):
                if not all(nested):
                    for i, info in items:
                        infos = self._add_info(infos, {key: info[key]}, i)
                    continue
                array = self._add_infos(infos.get(key, {}), list(zip(idx, values, strict=True)))
            else:
                array = infos.get(key)
                if array is None:
                    array = self._add_info({}, {key: values[0]}, idx[0])[key]
                for i, v in zip(idx, values, strict=True):
                    array[i] = v
            mask = infos.get(f"_{key}", np.zeros(self.num_envs, dtype=np.bool_))
            mask[idx] = True
            infos[key], infos[f"_{key}"] = array, mask
        return infos

    def close_extras(self, **kwargs: Any) -> None:
        """Close the single envs."""
        for env in self.envs:
            env.close()


def _masked(infos: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``infos`` with every entry and mask kept only where ``mask`` (zeros elsewhere)."""
    out: dict[str, Any] = {}
    for key, value in infos.items():
        if key.startswith("_"):
            out[key] = value & mask
        elif isinstance(value, dict):
            out[key] = _masked(value, mask)
        elif key in ("final_obs", "final_info"):
            continue
        else:
            arr = np.array(value, copy=True)
            arr[~mask] = 0
            out[key] = arr
    return out


def make_vector_env(env_id: str, num_envs: int = 1, **kwargs: Any) -> AIAUVVectorEnv:
    """:class:`AIAUVVectorEnv` of ``env_id`` (what the ids' ``vector_entry_point`` makes).

    Example:
        >>> envs = make_vector_env("aiauv_gym/AIAUVReach-v1", 32, action_mode="inputs")
        >>> obs, infos = envs.reset(seed=0)  # vehicle i: the single env's seed i
    """
    return AIAUVVectorEnv(env_id, num_envs, **kwargs)


def reach_vector_env(num_envs: int = 1, **kwargs: Any) -> AIAUVVectorEnv:
    """The ``vector_entry_point`` of ``aiauv_gym/AIAUVReach-v1``."""
    return AIAUVVectorEnv("aiauv_gym/AIAUVReach-v1", num_envs, **kwargs)


def station_keeping_vector_env(num_envs: int = 1, **kwargs: Any) -> AIAUVVectorEnv:
    """The ``vector_entry_point`` of ``aiauv_gym/AIAUVStationKeeping-v1``."""
    return AIAUVVectorEnv("aiauv_gym/AIAUVStationKeeping-v1", num_envs, **kwargs)


__all__ = [
    "BATCHED_ACTION_MODES",
    "AIAUVVectorEnv",
    "make_vector_env",
    "reach_vector_env",
    "station_keeping_vector_env",
]


def _prune(infos: dict[str, Any]) -> None:
    """Drop the entries no vehicle has (all-False mask), as ``SyncVectorEnv`` never adds them."""
    for key in [k for k in infos if not k.startswith("_")]:
        value = infos[key]
        if isinstance(value, dict):
            _prune(value)
        if not infos["_" + key].any():
            del infos[key], infos["_" + key]
