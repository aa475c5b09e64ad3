"""CLF-ECBF QP controllers: the hierarchical one (Algorithm 1) and the N-task one.

:class:`CLFECBFController` takes priority levels, each a list of equality tasks
(RES-CLF rows) and barriers (ECBF rows), and solves one QP per level through
:class:`~aiauv_gym.control.hierarchy.HierarchicalQP`: redundancy resolution,
dynamic control and control allocation in one go. The objective of every level is
the thesis's (5.79): ``||A u + b||^2`` with A, b stacked over every equality task,
plus a tiny ``regularization * ||u||^2`` that keeps the QP strictly convex.

Ready-made configurations of the thesis (Section 5.4):

* :func:`hierarchical_controller` — level 1: every barrier (hard) and the
  end-effector position and attitude tasks (5.81); level 2: base position and
  joint-velocity regulation (5.82).
* :func:`n_task_controller` — one QP with all four tasks, soft priority through
  the penalties W (5.80).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import UnionType
from typing import NamedTuple

import numpy as np

from aiauv_gym.control.barriers import Barrier, RateAwareECBF
from aiauv_gym.control.conditioning import check_conditioning, condition_objective
from aiauv_gym.control.context import ControlContext, build_context
from aiauv_gym.control.hierarchy import (
    HierarchicalQP,
    HierarchyResult,
    Level,
    LevelShape,
    Objective,
)
from aiauv_gym.control.qp import DEFAULT_BACKEND
from aiauv_gym.control.safe_set import MARGIN_KINDS, SafeSet
from aiauv_gym.control.tasks import (
    BasePositionTask,
    EndEffectorAttitudeTask,
    EndEffectorPositionTask,
    EqualityTask,
    JointPostureTask,
    JointVelocityTask,
)
from aiauv_gym.errors import ConfigurationError, check_choice
from aiauv_gym.model import AIAUV


class ControlStep(NamedTuple):
    """What one controller step returns.

    Attributes:
        u: Input to apply (thrusts [N], joint torques [N m]). Shape (m,).
        qp: The hierarchy's full result (status, fallback rung, slacks, timings).
        task_errors: ``{task name: ||y||}``.
        barrier_values: ``{barrier name: h}``.
        context: The per-step quantities (for logging and plots).
    """

    u: np.ndarray
    qp: HierarchyResult
    task_errors: dict[str, float]
    barrier_values: dict[str, float]
    context: ControlContext


class ControllerBase:
    """What every controller of the package shares (the runner's and the policies' interface).

    :class:`CLFECBFController` and
    :class:`~aiauv_gym.control.decoupled.DecoupledController` derive from it: the
    named-task look-up, the rate bound's anchor ``u_prev``, the barrier values and
    the initial-state check, and :meth:`compute` (the check of a caller's context).
    A subclass sets ``model``, ``tasks`` (its
    :class:`~aiauv_gym.control.tasks.EqualityTask` objects) and ``barriers`` (its
    :class:`~aiauv_gym.control.barriers.Barrier` objects), calls :meth:`reset` (or
    sets ``u_prev``) and implements ``_step(ctx)``, the step at a checked context.
    """

    model: AIAUV
    tasks: list[EqualityTask]
    barriers: list[Barrier]
    u_prev: np.ndarray

    @staticmethod
    def _check_levels(
        levels: Sequence[Sequence[object]], kinds: type | UnionType, what: str
    ) -> None:
        """Raise :class:`ConfigurationError` for no or empty levels or an item not of ``kinds``.

        ``what`` starts the message about a wrong item (its type's name follows).
        """
        if not levels or any(len(level) == 0 for level in levels):
            raise ConfigurationError("need at least one level and no empty level")
        for level in levels:
            for item in level:
                if not isinstance(item, kinds):
                    raise ConfigurationError(f"{what}, got {type(item).__name__}")

    @staticmethod
    def _check_names(tasks: Sequence[EqualityTask], barriers: Sequence[Barrier]) -> None:
        """Raise :class:`ConfigurationError` unless task and barrier names are unique."""
        names = [t.name for t in tasks] + [n for b in barriers for n in b.names]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"task and barrier names must be unique, got {names}")

    def reset(self, u0: np.ndarray | None = None) -> None:
        """Forget the previous input (the rate bound's anchor); zero by default.

        Args:
            u0: The new anchor [N, N m]. Shape (m,).
        """
        self.u_prev = np.zeros(self.model.n_inputs) if u0 is None else np.array(u0, dtype=float)

    def task(self, name: str) -> EqualityTask:
        """The equality task called ``name``."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(f"no task {name!r}; tasks are {[t.name for t in self.tasks]}")

    def check_initial_state(self, x: np.ndarray, t: float = 0.0) -> dict[str, float]:
        """Raise :class:`ConfigurationError` if a barrier is violated at ``x``.

        Returns the barrier values. Run this before a rollout: a start outside the
        safe set (obstacle containing the end-effector, joints beyond their limits,
        a singular actuator configuration) has no forward-invariance guarantee.
        """
        ctx = build_context(self.model, x, t)
        values = self._barrier_values(ctx)
        bad = {k: v for k, v in values.items() if v < 0}
        if bad:
            raise ConfigurationError(f"the initial state violates the barriers {bad} (h < 0)")
        return values

    def _barrier_values(self, ctx: ControlContext, outs: dict | None = None) -> dict[str, float]:
        """``{barrier name: h}`` at ``ctx`` (from ``outs[id(barrier)].h`` when given)."""
        values = {}
        for b in self.barriers:
            h = outs[id(b)].h if outs else b.values(ctx)
            values.update(zip(b.names, map(float, h), strict=True))
        return values

    def compute(
        self, x: np.ndarray, t: float = 0.0, ctx: ControlContext | None = None
    ) -> ControlStep:
        """One control step at state x and time t [s]; updates the rate-bound anchor.

        Args:
            x: State. Shape (13+2n,).
            t: Time [s].
            ctx: ``build_context(self.model, x, t)`` if the caller already has it (an
                env's :attr:`context`): it is used instead of evaluating the model
                again, after checking that it is at exactly x and t.

        Raises:
            ConfigurationError: If ``ctx`` is not at x and t.
        """
        if ctx is None:
            ctx = build_context(self.model, x, t)
        elif ctx.t != float(t) or ctx.x.tobytes() != self.model.check_state(x).tobytes():
            raise ConfigurationError("compute: ctx is not the context at the given x and t")
        return self._step(ctx)

    def _step(self, ctx: ControlContext) -> ControlStep:
        """The subclass's control step at the checked context ``ctx``."""
        raise NotImplementedError


class CLFECBFController(ControllerBase):
    """Strict-priority CLF-ECBF QP controller over any number of levels.

    Args:
        model: The vehicle model.
        levels: Highest priority first; each a sequence of
            :class:`~aiauv_gym.control.tasks.EqualityTask` and
            :class:`~aiauv_gym.control.barriers.Barrier` objects.
        u_max: Input bound |u| <= u_max [N, N m]; default the model's input limit.
        du_max: Rate bound |u_k - u_{k-1}| <= du_max per control step.
        backend: QP backend (see :mod:`aiauv_gym.control.qp`).
        regularization: Weight of ||u||^2 added to the objective.
        raise_on_failure: Raise :class:`~aiauv_gym.errors.QPError` instead of
            using the fallback ladder.
        rate_penalty: Weight lambda of ``lambda ||u - u_prev||^2`` added to every
            level's objective. The thesis objective ||Au + b||^2 is nearly singular
            in the redundant input directions, so without it the QP solution jumps
            between equivalent inputs from one step to the next (chattering at the
            rate bound). Zero by default (the thesis's objective).
        preserve: What each level carries down to the levels below it. ``"clf"``
            (default, thesis (3.63)-(3.64) literally): the scalar CLF rows
            ``L_g V_i u <= L_g V_i u*`` and the barrier rows. ``"outputs"``: also the
            full task input map, ``A_i u = A_i u*`` for every equality task of the
            level (two rows per output, within the hierarchy's ``carry_tol``), so a
            lower level cannot change a higher task's output derivative y^(r) at
            all, only act in its null space. The scalar CLF row alone leaves the
            lower level free to turn the higher task's error acceleration in the
            directions orthogonal to dV/d(eta); in a sampled loop that leaks into
            the higher task between samples (docs/controller.md, choice 6).
            ``"outputs"`` implies every row that ``"clf"`` carries.
        conditioning: How the nearly singular task objective is conditioned, one of
            :data:`~aiauv_gym.control.conditioning.CONDITIONINGS` (see that module);
            ``"none"`` by default (the thesis's objective).
        conditioning_kappa: The conditioning's relative weight (for ``"floor"`` and
            ``"ridge"``: the condition number of the objective's Hessian is kept
            below about ``1 / conditioning_kappa``).
        condition_levels: ``"last"`` (default): only the lowest level's objective is
            conditioned, so the choice among inputs the objective does not tell apart
            is made where nothing of higher priority is left to trade against it;
            ``"all"``: every level's.
        output_tol: Absolute slack [units of y^(r): m/s^2, rad/s^2] added to the
            carried output rows, ``|A_i u - A_i u*| <= tol + carry_tol``: a little room
            for the lower levels, which the exact rows together with the barrier rows
            carried at their values (3.64) leave almost none (the base then drifts
            while it could be held). 0 by default; 1e-4 in ``hierarchical_controller``.
        carry_barriers: How a level's barrier rows are carried to the levels below
            (:class:`~aiauv_gym.control.hierarchy.HierarchicalQP`): ``"value"``
            (default, thesis (3.64)) or ``"bound"`` (their own bound, as in HQP; the
            packaged scenario's, docs/controller.md choice 9).
        barrier_rows: ``"ecbf"`` (default, the thesis's rows (5.28)-(5.32): the ECBF
            condition on h_ddot at the sampling instant) or ``"rate_aware"``: every
            level's barrier rows from
            :class:`~aiauv_gym.control.barriers.RateAwareECBF` (the certified
            filter's sampled relative-degree-3 rows: the condition also one control
            period ahead, with the held input as state), which needs
            ``control_period``. Not the thesis's; for a vehicle held against a current,
            where h_ddot changes within a period (docs/ocean.md).
        control_period: The period over which the input is held [s]
            (``barrier_rows="rate_aware"`` only).
        rate_aware_poles: The poles p_1, p_2, p_3 [1/s] of those rows.
        row_uncertainty: With the rate-aware rows, a relative error ``mu`` of the
            model's accelerations the rows must hold against (the thrusters' and the
            joint torques' effect each off by a factor in ``[1 - mu, 1 + mu]``, the
            drift by ``mu`` of itself): four rows per scalar barrier
            (:func:`~aiauv_gym.control.barriers.rate_aware.robust_rows`), for model
            mismatch. ``None`` (default): the nominal rows.

    Attributes:
        context_fn: ``(x, t) -> ControlContext`` the rate-aware rows evaluate along the
            flow; ``None`` (default): :func:`~aiauv_gym.control.context.build_context`
            of ``model``. A caller whose step context carries more than the model
            (a disturbance estimate: :func:`~aiauv_gym.control.disturbed_context`)
            sets it to the same builder, so the flow sees the same ocean.
    """

    def __init__(
        self,
        model: AIAUV,
        levels: Sequence[Sequence[EqualityTask | Barrier]],
        u_max: float | None = None,
        du_max: float = 0.1,
        backend: str = DEFAULT_BACKEND,
        regularization: float = 1e-8,
        raise_on_failure: bool = False,
        rate_penalty: float = 0.0,
        preserve: str = "clf",
        output_tol: float = 0.0,
        conditioning: str = "none",
        conditioning_kappa: float = 1e-4,
        condition_levels: str = "last",
        carry_barriers: str = "value",
        barrier_rows: str = "ecbf",
        control_period: float | None = None,
        rate_aware_poles: Sequence[float] = (1.0, 2.0, 6.0),
        row_uncertainty: float | None = None,
    ) -> None:
        self._check_levels(
            levels, EqualityTask | Barrier, "level items must be EqualityTask or Barrier"
        )
        self.model = model
        self.levels = [list(level) for level in levels]
        self.tasks = [t for level in self.levels for t in level if isinstance(t, EqualityTask)]
        self.barriers = [b for level in self.levels for b in level if isinstance(b, Barrier)]
        if not self.tasks:
            raise ConfigurationError("the controller needs at least one equality task")
        self._check_names(self.tasks, self.barriers)
        self.u_max = float(model.params.input_limit if u_max is None else u_max)
        self.du_max = float(du_max)
        self.regularization = float(regularization)
        self.rate_penalty = float(rate_penalty)
        self.conditioning, self.conditioning_kappa = check_conditioning(
            conditioning, conditioning_kappa
        )
        if condition_levels not in ("last", "all"):
            raise ConfigurationError(
                f"condition_levels must be 'last' or 'all', got {condition_levels!r}"
            )
        self.condition_levels = condition_levels
        check_choice("preserve", preserve, PRESERVE_MODES)
        self.preserve = preserve
        check_choice("barrier_rows", barrier_rows, BARRIER_ROWS)
        if row_uncertainty is not None:
            if barrier_rows != "rate_aware":
                raise ConfigurationError('row_uncertainty needs barrier_rows="rate_aware"')
            if not 0.0 <= float(row_uncertainty) < 1.0:
                raise ConfigurationError(
                    f"row_uncertainty must be in [0, 1), got {row_uncertainty}"
                )
        self.row_uncertainty = None if row_uncertainty is None else float(row_uncertainty)
        per = 1 if self.row_uncertainty is None else 4
        shapes = [self._shape(level, preserve == "outputs", per) for level in self.levels]
        self.qp = HierarchicalQP(
            model.n_inputs,
            shapes,
            self.u_max,
            self.du_max,
            backend=backend,
            raise_on_failure=raise_on_failure,
            output_tol=output_tol,
            carry_barriers=carry_barriers,
        )
        self.u_prev = np.zeros(model.n_inputs)
        self.barrier_rows = barrier_rows
        self._rate_aware: RateAwareECBF | None = None
        if barrier_rows == "rate_aware":
            if control_period is None:
                raise ConfigurationError('barrier_rows="rate_aware" needs control_period')
            self._rate_aware = RateAwareECBF(model, control_period, rate_aware_poles)
        self.context_fn: Callable[[np.ndarray, float], ControlContext] | None = None

    @staticmethod
    def _shape(level: list, outputs: bool, per: int = 1) -> LevelShape:
        tasks = [i for i in level if isinstance(i, EqualityTask)]
        bars = [b for b in level if isinstance(b, Barrier)]
        n_soft = per * sum(b.size for b in bars if b.slack_weight is not None)
        n_hard = per * sum(b.size for b in bars if b.slack_weight is None)
        n_task = sum(t.dim for t in tasks) if outputs else 0
        return LevelShape(len(tasks), n_hard, n_soft, n_task)

    def objectives(self, ios: list, ctx: ControlContext | None = None) -> list[Objective]:
        """One objective per level: conditioned per ``condition_levels``.

        Args:
            ios: The tasks' :class:`~aiauv_gym.control.tasks.IOTerms`.
            ctx: The step's context; needed for ``conditioning="internal_force"``
                (the actuator matrix B).
        """
        n = len(self.levels)
        if self.conditioning == "none" or self.condition_levels == "all" or n == 1:
            return [self.objective(ios, ctx)] * n
        AtA, c = self._task_quadratic(ios)
        B = None if ctx is None else ctx.terms.B
        H = condition_objective(AtA, self.conditioning, self.conditioning_kappa, B)
        return [self._objective(AtA.copy(), c)] * (n - 1) + [self._objective(H, c)]

    @staticmethod
    def _task_quadratic(ios: list) -> tuple[np.ndarray, np.ndarray]:
        """``(A^T A, 2 A^T b)`` of the stacked tasks."""
        A = np.vstack([io.A for io in ios])
        b = np.concatenate([io.b for io in ios])
        return A.T @ A, 2.0 * (A.T @ b)

    def _objective(self, H: np.ndarray, c: np.ndarray) -> Objective:
        """Add the regularization and the rate penalty to ``(H, c)`` (H is modified)."""
        lam = self.rate_penalty
        H.flat[:: H.shape[0] + 1] += self.regularization + lam  # the diagonal, in place
        return Objective(H, c - 2.0 * lam * self.u_prev if lam else c)

    def objective(
        self, ios: list, ctx: ControlContext | None = None, conditioned: bool = True
    ) -> Objective:
        """||A u + b||^2 over the stacked equality tasks (5.79), conditioned and regularised.

        ``H = A^T A + R + (regularization + rate_penalty) I`` with R the conditioning
        (:mod:`~aiauv_gym.control.conditioning`), ``c = 2 A^T b - 2 rate_penalty u_prev``.

        Args:
            ios: The tasks' :class:`~aiauv_gym.control.tasks.IOTerms`.
            ctx: The step's context; needed for ``conditioning="internal_force"``
                (the actuator matrix B).
            conditioned: Apply the controller's ``conditioning`` (False: only the
                absolute regularization and the rate penalty).
        """
        H, c = self._task_quadratic(ios)
        if conditioned and self.conditioning != "none":
            B = None if ctx is None else ctx.terms.B
            H = condition_objective(H, self.conditioning, self.conditioning_kappa, B)
        return self._objective(H, c)

    def _step(self, ctx: ControlContext) -> ControlStep:
        """One step at ``ctx`` (see :meth:`ControllerBase.compute`)."""
        ios, errors, outs = {}, {}, {}
        levels = []
        outputs = self.preserve == "outputs"
        for level in self.levels:
            clf_rows, bar_rows, task_rows = [], [], []
            bars, bar_outs = [], []
            for item in level:
                if isinstance(item, EqualityTask):
                    io = item.io_terms(ctx)
                    ios[item.name] = io
                    y = io.eta[: item.dim]
                    errors[item.name] = math.sqrt(float(y @ y))
                    clf_rows.append(item.clf_row(ctx, io))
                    if outputs:
                        task_rows.append(io.A)
                else:
                    out = item.output(ctx)
                    outs[id(item)] = out
                    if self._rate_aware is None:
                        bar_rows.extend(item.rows(ctx, out))
                    else:
                        bars.append(item)
                        bar_outs.append(out)
            if bars:
                bar_rows = self._rate_aware.rows(
                    bars,
                    ctx,
                    self.u_prev,
                    bar_outs,
                    context_fn=self.context_fn,
                    uncertainty=self.row_uncertainty,
                )
            levels.append(Level(clf_rows, bar_rows, np.vstack(task_rows) if outputs else None))
        result = self.qp.solve(levels, self.objectives(list(ios.values()), ctx), self.u_prev)
        self.u_prev = result.u.copy()
        return ControlStep(result.u, result, errors, self._barrier_values(ctx, outs), ctx)


BARRIER_ROWS = ("ecbf", "rate_aware")
"""The barrier rows :class:`CLFECBFController` can build (its ``barrier_rows``)."""

#: CLF-row normalisation per thesis task (docs/controller.md, choice 2): the tracking
#: tasks' rows are divided by sqrt(V); the joint-velocity task (relative degree 1,
#: a damping task) keeps the literal row, whose sqrt(V) form is a relay in the
#: direction of theta_dot around theta_dot = 0 and makes the N-task QP chatter.
DEFAULT_NORMALIZATION: dict[str, str] = {
    "ee_position": "sqrt",
    "ee_attitude": "sqrt",
    "base_position": "sqrt",
    "joint_velocity": "none",
}


@dataclass(frozen=True)
class ThesisGains:
    """RES-CLF rates and penalties (Table 5.2) and ECBF gains of the thesis scenario.

    ``tightening`` is the sampling margin of every barrier row (in each barrier's
    units, see :class:`~aiauv_gym.control.barriers.Barrier`); the thesis has none,
    1e-3 keeps the sampled closed loop inside the true safe set (docs/controller.md).
    ``clf_normalization`` is one mode of
    :data:`~aiauv_gym.control.tasks.base.NORMALIZATIONS` for every task or a mapping
    task name -> mode (default :data:`DEFAULT_NORMALIZATION`); ``clf_value_offset``
    is V0 of the ``"smooth"`` rows. ``posture_epsilon`` (None: no posture task) and
    ``posture_weight`` configure the optional :class:`JointPostureTask` (literal CLF
    row), which the ready-made controllers put at their lowest priority.
    """

    epsilon: tuple[float, float, float, float] = (1.2, 0.2, 1.2, 0.5)
    weights: tuple[float, float, float, float] = (60.0, 60.0, 10.0, 10.0)
    ecbf_gains: tuple[float, float] = (3.0, 4.0)
    sigma_min: float = 0.1
    obstacle_margin: float = 0.02
    tightening: float = 1e-3
    clf_normalization: str | Mapping[str, str] = field(
        default_factory=lambda: dict(DEFAULT_NORMALIZATION)
    )
    clf_value_offset: float = 1e-6
    posture_epsilon: float | None = None
    posture_weight: float = 1.0


class ThesisTasks(NamedTuple):
    """The four equality tasks and the barriers of thesis Section 5.2-5.3."""

    ee_position: EndEffectorPositionTask
    ee_attitude: EndEffectorAttitudeTask
    base_position: BasePositionTask
    joint_velocity: JointVelocityTask
    barriers: list[Barrier]
    posture: JointPostureTask | None = None


THESIS_TASK_NAMES = ("ee_position", "ee_attitude", "base_position", "joint_velocity")


def task_normalizations(spec: str | Mapping[str, str]) -> dict[str, str]:
    """CLF-row normalisation per thesis task: one mode for all, or a mode per task name.

    Raises:
        ConfigurationError: For a mapping that does not name exactly the four tasks.
    """
    if isinstance(spec, str):
        return dict.fromkeys(THESIS_TASK_NAMES, spec)
    spec = dict(spec)
    if set(spec) != set(THESIS_TASK_NAMES):
        raise ConfigurationError(
            f"clf_normalization per task must name exactly {THESIS_TASK_NAMES}, got {sorted(spec)}"
        )
    return spec


def thesis_tasks(
    model: AIAUV,
    obstacles: Sequence[tuple[Sequence[float], float]] = (),
    gains: ThesisGains | None = None,
    actuation_barrier: bool = True,
) -> ThesisTasks:
    """Build the tasks and barriers of the thesis for ``model``.

    Args:
        model: The vehicle.
        obstacles: Spheres ``(centre [m], radius [m])`` in the world frame; one
            collision barrier each.
        gains: Task and barrier parameters; default :class:`ThesisGains`.
        actuation_barrier: Include the actuation-index barrier sigma_b >= sigma_min.
    """
    g = ThesisGains() if gains is None else gains
    eps, w = g.epsilon, g.weights
    safe_set = SafeSet(model, obstacles, g.obstacle_margin, g.sigma_min)
    kinds = MARGIN_KINDS if actuation_barrier else ("obstacle", "joint_limits")
    barriers = safe_set.barriers(gains=g.ecbf_gains, row_tightening=g.tightening, kinds=kinds)
    norm = task_normalizations(g.clf_normalization)
    tasks = ThesisTasks(
        EndEffectorPositionTask(eps[0], w[0], normalization=norm["ee_position"]),
        EndEffectorAttitudeTask(eps[1], w[1], normalization=norm["ee_attitude"]),
        BasePositionTask(eps[2], w[2], normalization=norm["base_position"]),
        JointVelocityTask(
            model.n_joints, epsilon=eps[3], weight=w[3], normalization=norm["joint_velocity"]
        ),
        barriers,
        None
        if g.posture_epsilon is None
        else JointPostureTask(model.n_joints, g.posture_epsilon, g.posture_weight),
    )
    if not g.clf_value_offset > 0:
        raise ConfigurationError(f"clf_value_offset must be positive, got {g.clf_value_offset}")
    for task in tasks[:4]:
        task.value_offset = float(g.clf_value_offset)
    return tasks


PRESERVE_MODES = ("clf", "outputs")

#: Defaults of the ready-made controllers beyond the thesis's numbers (measured in
#: ``docs/controller.md``, choice 1): the objective's Hessian gets an eigenvalue floor
#: of 1e-4 times its largest eigenvalue on the lowest level; no penalty on input
#: changes (the thesis has none; with the conditioning it is not needed).
RECOMMENDED: dict[str, object] = {
    "rate_penalty": 0.0,
    "conditioning": "floor",
    "conditioning_kappa": 1e-4,
}


def hierarchical_controller(
    model: AIAUV, tasks: ThesisTasks, **kwargs: object
) -> CLFECBFController:
    """The thesis's two-level task-priority controller (5.81)-(5.82).

    Keyword arguments go to :class:`CLFECBFController`; :data:`RECOMMENDED` and
    ``preserve="outputs"`` with ``output_tol=1e-4`` fill those not given (pass
    ``preserve="clf"`` for the thesis's literal carried rows; ``carry_barriers="bound"``
    is the packaged scenario's, docs/controller.md choice 9).
    """
    kwargs = {**RECOMMENDED, "preserve": "outputs", "output_tol": 1e-4, **kwargs}
    level1 = [*tasks.barriers, tasks.ee_position, tasks.ee_attitude]
    level2 = [tasks.base_position, tasks.joint_velocity]
    if tasks.posture is not None:
        level2.append(tasks.posture)
    return CLFECBFController(model, [level1, level2], **kwargs)


def n_task_controller(model: AIAUV, tasks: ThesisTasks, **kwargs: object) -> CLFECBFController:
    """The thesis's single-QP N-task controller with soft priority (5.80).

    Keyword arguments as for :func:`hierarchical_controller`.
    """
    kwargs = {**RECOMMENDED, **kwargs}
    level = [
        *tasks.barriers,
        tasks.ee_position,
        tasks.ee_attitude,
        tasks.base_position,
        tasks.joint_velocity,
    ]
    if tasks.posture is not None:
        level.append(tasks.posture)
    return CLFECBFController(model, [level], **kwargs)
