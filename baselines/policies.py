"""Baseline policies with stable-baselines3's ``predict`` interface.

* :class:`ReferencePolicy`: the CLF-ECBF QP controller of :mod:`aiauv_gym.control`
  (hierarchical, Algorithm 1, or the N-task QP) driving the end-effector to the
  env's target. It reads the vehicle state, target, obstacle and previous input from
  the env it was built with (``env.unwrapped.feedback_state``: the true state, or the
  noisy estimate with ``feedback="estimated"``), never from the observation, so it
  stays correct under observation wrappers (``NormalizeObservation``, frame stacks,
  noise). It works on single envs and on VecEnvs (SB3's and Gymnasium's; through
  ``get_attr`` for subprocess ones), and
  ``stable_baselines3.common.evaluation.evaluate_policy`` scores it like an agent.
  With ``disturbance="observer"`` it estimates the ocean current and a generalised
  force residual online (:class:`~aiauv_gym.control.disturbance.DisturbanceObserver`,
  from the states it reads and the inputs applied) and its QPs use them: the current
  in the model's relative-velocity damping and added mass, the residual as a
  feed-forward force (docs/ocean.md).
* :class:`RandomPolicy` and :class:`ZeroPolicy`.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from aiauv_gym.control.controller import (
    BARRIER_ROWS,
    RECOMMENDED,
    CLFECBFController,
    ThesisGains,
    hierarchical_controller,
    n_task_controller,
    thesis_tasks,
)
from aiauv_gym.control.decoupled import decoupled_controller
from aiauv_gym.control.disturbance import DisturbanceObserver, disturbed_context
from aiauv_gym.control.hierarchy import CARRY_BARRIERS
from aiauv_gym.control.tasks import BaseAttitudeTask
from aiauv_gym.errors import ConfigurationError, check_choice
from aiauv_gym.model import AIAUV

KINDS = ("hierarchical", "n_task", "decoupled")
DISTURBANCE_MODES = ("none", "observer", "oracle")
"""What the reference controller's model knows of the ocean: nothing (still water),
the online estimate, or (for diagnosis only) the env's true current."""

DISTURBANCE_GAINS = ThesisGains(tightening=0.01)
"""Default gains with ``disturbance="observer"`` or ``"oracle"``: the thesis's, with a
barrier tightening of 0.01 (instead of 1e-3) for the estimate's error and the larger
inter-sample motion of a vehicle held against a current (docs/ocean.md)."""

MISMATCH_OBSERVER: dict[str, Any] = {"input_gains": "thrusters", "residual_time_constant": 0.5}
"""Observer options for a plant whose parameters differ from the model's (pass as
``ReferencePolicy(..., disturbance="observer", observer=MISMATCH_OBSERVER)``): a gain
per thruster estimated with the current, and a residual that follows in 0.5 s
instead of 5 s. A thrust or damping error is a force that follows the commanded
input and the motion; the default 5 s residual lags it, the ECBF rows then predict
an acceleration the plant does not produce and the joints settle past their limits
(docs/ocean.md, "Mismatch"). With sensor noise the fast residual passes more
noise into the model."""

UNKNOWN_OCEAN_GAINS = ThesisGains(tightening=0.03, weights=(60.0, 60.0, 60.0, 10.0))
"""Gains of :data:`UNKNOWN_OCEAN`: the thesis's with a barrier tightening of 0.03 and the
base tasks' CLF slack weight 60 instead of 10 (Table 5.2's base-position weight; the
base-attitude task takes it too). Both measured (docs/ocean.md, "The recommended
configuration for an unknown ocean"): in a current the base must be held against a
steady force, and with weight 10 the lower level lets the base task's slack grow with
its error, so in some starts the base drifts with the water (0.1 m/s, 3.7 m in a
minute) until the arm's reach is used up; with 60 it stays within about 0.5 m. The
rows robust to a 15 % acceleration error do not cover the -15 % plant in a current
(masses x0.85, thrust and damping x1.15: the input's and the drag's effects off by up to
1.35); with the 0.01 of :data:`DISTURBANCE_GAINS` one episode of 20 went below a joint
limit."""

UNKNOWN_OCEAN: dict[str, Any] = {
    "disturbance": "observer",
    "observer": MISMATCH_OBSERVER,
    "base_attitude": True,
    "barrier_rows": "rate_aware",
    "row_uncertainty": 0.15,
    "carry_barriers": "bound",
    "gains": UNKNOWN_OCEAN_GAINS,
}
"""The reference controller's options for an ocean it does not know:
``ReferencePolicy(env, "hierarchical", **UNKNOWN_OCEAN)``. The online current and
thrust-gain estimate, the base attitude held, the rate-aware barrier rows robust to a
15 % acceleration error and carried to the lower level at their bounds, the base tasks
weighted 60 and a 0.03 barrier tightening (:data:`UNKNOWN_OCEAN_GAINS`). Measured on
Reach, inputs mode (docs/ocean.md): 60 seeded episodes of a 0.25 m/s current from 8
directions, alone and with +-15 % mismatch, and +-15 % in still water: 60 of 60 each,
no violating step; not for sensor noise."""


class ReferencePolicy:
    """The thesis's CLF-ECBF QP controller as an SB3-style policy.

    Args:
        env: The AIAUV env or VecEnv the policy acts in (possibly wrapped): it is read at
            every step for the state, target, obstacle and previous input, so it must
            be the env whose observations are passed to :meth:`predict`.
        kind: ``"hierarchical"`` (two levels, (5.81)-(5.82)), ``"n_task"`` (5.80) or
            ``"decoupled"`` (the kinematic / velocity / allocation baseline of
            :mod:`aiauv_gym.control.decoupled`, same tasks and priorities).
        hold_base: Regulate the base to where it was at the episode start (the
            lower-priority base-position task); otherwise the task follows the base.
        disturbance: One of :data:`DISTURBANCE_MODES`: ``"none"`` (default; the
            still-water nominal model), ``"observer"`` (a
            :class:`~aiauv_gym.control.disturbance.DisturbanceObserver` per sub-env,
            reset at every episode start, updated from the previous and the present
            state and the applied input: its current goes into the QPs' model, its
            residual in as a feed-forward force), or ``"oracle"`` (the env's true
            current, read from the env: what a perfect estimate would give; for
            measurements, not a real vehicle).
        observer: Keyword arguments of the
            :class:`~aiauv_gym.control.disturbance.DisturbanceObserver`
            (:data:`MISMATCH_OBSERVER` for a plant with parameter errors).
        base_attitude: Add a :class:`~aiauv_gym.control.tasks.BaseAttitudeTask`
            holding the base attitude of the episode start, with the base-position
            task (lowest level of the hierarchical controller; in the N-task QP with
            the base-position task's weight). Not in the thesis; off by default.
        gains: Task and barrier parameters (default
            :class:`~aiauv_gym.control.controller.ThesisGains`, or
            :data:`DISTURBANCE_GAINS` with a disturbance model).
        barrier_rows: The QP controllers' barrier rows, ``"ecbf"`` (default, the
            thesis's) or ``"rate_aware"`` (conditions over the control period too;
            :class:`~aiauv_gym.control.controller.CLFECBFController`): for a vehicle
            held against a current, where the sampled rows let joints settle past
            their limits (docs/ocean.md). Not for ``"decoupled"``.
        row_uncertainty: With ``barrier_rows="rate_aware"``, the relative error of
            the model's accelerations those rows hold against (the controller's
            ``row_uncertainty``): for model mismatch. ``None`` (default): none.
        carry_barriers: How the hierarchical controller carries a level's barrier
            rows to the level below (:class:`~aiauv_gym.control.hierarchy.HierarchicalQP`):
            ``"value"`` (default, the thesis's (3.64)) or ``"bound"`` (their own
            bound). In a current the values leave the base tasks of the lower level
            too little room and the base drifts with the water (docs/ocean.md).
    """

    def __init__(
        self,
        env: Any,
        kind: str = "hierarchical",
        hold_base: bool = True,
        disturbance: str = "none",
        observer: dict[str, Any] | None = None,
        gains: ThesisGains | None = None,
        base_attitude: bool = False,
        barrier_rows: str = "ecbf",
        row_uncertainty: float | None = None,
        carry_barriers: str = "value",
    ):
        if kind not in KINDS:
            raise ConfigurationError(f"kind must be one of {KINDS}, got {kind!r}")
        if kind == "decoupled" and base_attitude:
            raise ConfigurationError(
                "base_attitude=True is for the QP controllers, not 'decoupled'"
            )
        if disturbance not in DISTURBANCE_MODES:
            raise ConfigurationError(
                f"disturbance must be one of {DISTURBANCE_MODES}, got {disturbance!r}"
            )
        check_choice("barrier_rows", barrier_rows, BARRIER_ROWS)
        if kind == "decoupled" and barrier_rows != "ecbf":
            raise ConfigurationError("barrier_rows is for the QP controllers, not 'decoupled'")
        self.barrier_rows = barrier_rows
        if row_uncertainty is not None and barrier_rows != "rate_aware":
            raise ConfigurationError('row_uncertainty needs barrier_rows="rate_aware"')
        self.row_uncertainty = row_uncertainty
        check_choice("carry_barriers", carry_barriers, CARRY_BARRIERS)
        if kind == "decoupled" and carry_barriers != "value":
            raise ConfigurationError("carry_barriers is for the QP controllers, not 'decoupled'")
        self.carry_barriers = carry_barriers
        base = _unwrapped(env)
        self.env = env
        self.kind = kind
        self.hold_base = hold_base
        self.disturbance = disturbance
        self.observer_kwargs = dict(observer or {})
        self.gains = DISTURBANCE_GAINS if gains is None and disturbance != "none" else gains
        self.dt = float(base.dt)
        self.base_attitude = bool(base_attitude)
        self.model = AIAUV(max_substep=base.model.max_substep)
        self.input_limit = float(base.input_limit)
        self.du_max = float(base.du_max)
        self.margin = float(base.obstacle_margin)
        self.sigma_min = float(base.sigma_min)
        self.n_state = self.model.n_state
        self._slots: list[dict[str, Any] | None] = []
        self.last_steps: list[Any] = []

    # -------------------------------------------------------------- read
    _ATTRS = ("feedback_state", "target", "obstacles", "last_input", "step_count")

    def _read(self, index: int) -> dict[str, Any]:
        """State, target, obstacle, previous input and step count of sub-env ``index``."""
        env = self.env
        names = self._ATTRS + (("current_velocity",) if self.disturbance == "oracle" else ())
        if hasattr(env, "unwrapped") and hasattr(env.unwrapped, "observation_structure"):
            values = [getattr(env.unwrapped, a) for a in names]
        elif hasattr(env, "envs"):  # SB3 DummyVecEnv, Gymnasium SyncVectorEnv
            base = env.envs[index].unwrapped
            values = [getattr(base, a) for a in names]
        elif hasattr(env, "get_attr"):  # SB3 SubprocVecEnv, Gymnasium AsyncVectorEnv
            values = [self._remote(a, index) for a in names]
        else:
            raise ConfigurationError(f"cannot read the vehicle state of {env!r}")
        x, target, obstacles, u_prev, steps = values[:5]
        return {
            "steps": int(steps),
            "current": np.asarray(values[5], dtype=np.float64) if len(values) > 5 else None,
            "x": np.asarray(x, dtype=np.float64),
            "target_position": np.asarray(target[0], dtype=np.float64),
            "target_quaternion": np.asarray(target[1], dtype=np.float64),
            "obstacles": [(np.asarray(c, dtype=np.float64), float(r)) for c, r in obstacles],
            "u_prev": np.asarray(u_prev, dtype=np.float64),
        }

    def _remote(self, name: str, index: int) -> Any:
        try:
            return self.env.get_attr(name, [index])[0]  # SB3
        except TypeError:
            return self.env.get_attr(name)[index]  # Gymnasium vector envs

    def _controller(self, obstacles: list[tuple[np.ndarray, float]]):
        tasks = thesis_tasks(self.model, obstacles=obstacles, gains=self.gains)
        if self.kind == "decoupled":
            ctrl = decoupled_controller(
                self.model, tasks, du_max=self.du_max, control_period=self.dt
            )
            return tasks, ctrl, None
        rows = {"barrier_rows": self.barrier_rows}
        if self.barrier_rows != "ecbf":
            rows["control_period"] = self.dt
        if self.row_uncertainty is not None:
            rows["row_uncertainty"] = self.row_uncertainty
        if self.carry_barriers != "value":
            rows["carry_barriers"] = self.carry_barriers
        if not self.base_attitude:
            build = hierarchical_controller if self.kind == "hierarchical" else n_task_controller
            return tasks, build(self.model, tasks, du_max=self.du_max, **rows), None
        g = self.gains if self.gains is not None else ThesisGains()
        eps, w = g.epsilon[2], g.weights[2]  # the base-position task's
        att = BaseAttitudeTask(epsilon=eps, weight=w)
        att.value_offset = tasks.base_position.value_offset
        level1 = [*tasks.barriers, tasks.ee_position, tasks.ee_attitude]
        level2 = [tasks.base_position, att, tasks.joint_velocity]
        if self.kind == "hierarchical":  # as hierarchical_controller, one task more
            kwargs = {**RECOMMENDED, "preserve": "outputs", "output_tol": 1e-4}
            levels = [level1, level2]
        else:
            kwargs, levels = dict(RECOMMENDED), [level1 + level2]
        ctrl = CLFECBFController(self.model, levels, du_max=self.du_max, **kwargs, **rows)
        return tasks, ctrl, att

    def _slot(self, i: int, data: dict[str, Any], start: bool) -> dict[str, Any]:
        while len(self._slots) <= i:
            self._slots.append(None)
        slot = self._slots[i]
        centre = np.array([c for c, _ in data["obstacles"]])
        new_episode = start or data["steps"] == 0
        if new_episode or slot is None or np.linalg.norm(slot["centre"] - centre) > 1e-3:
            tasks, ctrl, att = self._controller(data["obstacles"])
            slot = {"tasks": tasks, "ctrl": ctrl, "centre": centre, "base": data["x"][:3].copy()}
            if att is not None:
                att.set_reference(data["x"][3:7])
            if self.disturbance == "observer":
                observer = DisturbanceObserver(self.model, self.dt, **self.observer_kwargs)
                slot["observer"] = observer
                if self.barrier_rows == "rate_aware":  # the flow sees the same estimate
                    ctrl.context_fn = lambda xf, tf: observer.context(self.model, xf, tf)
            self._slots[i] = slot
        return slot

    def _context(self, slot: dict[str, Any], data: dict[str, Any]):
        """The controller's context at the state read, with what is known of the ocean."""
        x = data["x"]
        if self.disturbance == "oracle":
            self.model.set_current(data["current"])
            return disturbed_context(self.model, x)
        if self.disturbance == "none":
            return None
        observer = slot["observer"]
        last = slot.get("x_last")
        if last is not None and data["steps"] == slot["steps_last"] + 1:
            observer.update(last, data["u_prev"], x)
        slot["x_last"], slot["steps_last"] = x.copy(), data["steps"]
        return observer.context(self.model, x)

    def estimate(self, index: int = 0):
        """The disturbance estimate of sub-env ``index`` (``"observer"`` mode), else ``None``."""
        if self.disturbance != "observer" or index >= len(self._slots) or not self._slots[index]:
            return None
        return self._slots[index]["observer"].estimate

    def act(self, obs: np.ndarray, index: int = 0, episode_start: bool = False) -> np.ndarray:
        """Input (scaled to an action in [-1, 1]) for one observation."""
        data = self._read(index)
        slot = self._slot(index, data, episode_start)
        tasks, ctrl = slot["tasks"], slot["ctrl"]
        tasks.ee_position.set_reference(data["target_position"])
        tasks.ee_attitude.set_reference(data["target_quaternion"])
        tasks.base_position.set_reference(slot["base"] if self.hold_base else data["x"][:3])
        ctrl.u_prev = np.clip(data["u_prev"], -self.input_limit, self.input_limit)
        step = ctrl.compute(data["x"], ctx=self._context(slot, data))
        self.last_steps[index : index + 1] = [step]
        return (step.u / self.input_limit).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """SB3's predict: actions for one observation or a batch (one per sub-env).

        The observation only fixes the batch size: the policy reads the env's state.
        """
        obs = np.asarray(observation)
        if obs.ndim == 1:
            start = bool(np.any(episode_start)) if episode_start is not None else False
            return self.act(obs, 0, start), state
        starts = np.zeros(len(obs), bool) if episode_start is None else np.asarray(episode_start)
        while len(self.last_steps) < len(obs):
            self.last_steps.append(None)
        actions = [self.act(o, i, bool(starts[i])) for i, o in enumerate(obs)]
        return np.stack(actions), state


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]^15`` from a seeded generator."""

    def __init__(self, n_inputs: int = 15, seed: int | None = 0):
        self.n_inputs = n_inputs
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """Random action(s) shaped like the observation batch."""
        obs = np.asarray(observation)
        shape = (self.n_inputs,) if obs.ndim == 1 else (len(obs), self.n_inputs)
        return self.rng.uniform(-1.0, 1.0, shape).astype(np.float32), state


class ZeroPolicy:
    """Zero input (all thrusters and joints off)."""

    def __init__(self, n_inputs: int = 15):
        self.n_inputs = n_inputs

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """Zero action(s) shaped like the observation batch."""
        obs = np.asarray(observation)
        shape = (self.n_inputs,) if obs.ndim == 1 else (len(obs), self.n_inputs)
        return np.zeros(shape, np.float32), state


class LinearTaskPolicy:
    """``a = clip(-gain * error, -1, 1)``: the fixed baseline of the task action modes.

    * ``"task"``: the error is ``(ee_position_error, ee_attitude_error)`` and the
      action moves the set-point from the end-effector by ``task_position_step * a``;
    * ``"task_rates"``: the error is ``(setpoint_position_error,
      setpoint_attitude_error)`` and the action moves the persistent set-point by
      ``task_position_step * a`` per step.

    The errors are observed in the base frame and the action acts in the base frame,
    so the default ``gain = 1 / task_position_step`` (10 and 100 1/m) commands the
    target itself once it is within one step, and a full step towards it before.

    Args:
        env: A task-mode AIAUV env (or a wrapper of one), its observation with the
            error blocks above.
        gain: The feedback gain on both errors (default ``1 / task_position_step``).
    """

    def __init__(self, env: Any, gain: float | None = None):
        base = env.unwrapped
        mode = getattr(base, "action_mode", None)
        if mode not in ("task", "task_rates"):
            raise ConfigurationError(
                f"LinearTaskPolicy needs action_mode 'task' or 'task_rates', the env has {mode!r}"
            )
        prefix = "ee" if mode == "task" else "setpoint"
        names = (f"{prefix}_position_error", f"{prefix}_attitude_error")
        sl, start = {}, 0
        for name, size in base.observation_structure.items():
            sl[name] = slice(start, start + size)
            start += size
        missing = [n for n in names if n not in sl]
        if missing:
            raise ConfigurationError(f"LinearTaskPolicy needs the observation blocks {missing}")
        self._pos, self._att = sl[names[0]], sl[names[1]]
        step = base._actions.position_step
        self.gain = float(1.0 / step if gain is None else gain)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The action(s) of the observation (batch), SB3's ``predict`` signature."""
        obs = np.asarray(observation, dtype=np.float64)
        err = np.concatenate([obs[..., self._pos], obs[..., self._att]], axis=-1)
        return np.clip(-self.gain * err, -1.0, 1.0).astype(np.float32), state


def _unwrapped(env: Any) -> Any:
    """The base AIAUV env of an env, a wrapper or a VecEnv (its first env)."""
    if hasattr(env, "unwrapped") and hasattr(env.unwrapped, "observation_structure"):
        return env.unwrapped
    if hasattr(env, "envs"):
        return env.envs[0].unwrapped
    if hasattr(env, "get_attr"):  # subprocess vector envs: the constants by name
        names = ("model", "input_limit", "du_max", "obstacle_margin", "sigma_min", "dt")
        try:
            values = [env.get_attr(n, [0])[0] for n in names]  # SB3
        except TypeError:
            values = [env.get_attr(n)[0] for n in names]  # Gymnasium
        return SimpleNamespace(**dict(zip(names, values, strict=True)))
    raise ConfigurationError(f"cannot find an AIAUV env in {env!r}")
