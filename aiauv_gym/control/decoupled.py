r"""The decoupled architecture: kinematic task priority, velocity control, allocation.

The thesis's central claim (Chapter 1, Figure 1.2; Section 5.5) is that the classical
*decoupled* chain loses task priority as soon as the commanded forces cannot be
allocated within the input and rate limits, while the unified QP of
:mod:`aiauv_gym.control.controller` keeps it. This module is that chain, as a
baseline, built from the textbook forms:

1. **Kinematic layer** (velocity level, no dynamics): a singularity-robust
   multiple-task-priority inverse kinematics (Chiaverini 1997; its closed-loop form
   for any number of tasks, Antonelli 2009) with set-based tasks handled as in Moe,
   Antonelli, Teel, Pettersen and Schrimpf (2016). Every task i has an output
   y_i(q, t) with ``y_i_dot = J_i zeta + c_i`` (J_i the same Jacobian the QP tasks use,
   c_i the reference's feed-forward) and the desired first-order error dynamics
   ``y_i_dot = -lambda_i y_i``, i.e. the task velocity ``xdot_i = -lambda_i y_i - c_i``.
   Velocity-level tasks (the joint-rate regulation, y = J zeta) ask for
   ``J_i zeta = 0``. The reference generalised velocity is

   .. math::
       \zeta_{ref} = \sum_i N^A_{i-1} J_i^{\#} \dot x_i, \qquad
       N^A_{i-1} = I - (J^A_{i-1})^{+} J^A_{i-1},

   with ``J^A_{i-1}`` the stack of the Jacobians of the levels above i (the augmented
   projector, so a lower level never acts on a higher level's task velocity, whatever
   their ranks), ``J_i^#`` the damped least-squares inverse
   ``J^T (J J^T + mu^2 I)^{-1}`` (Nakamura and Hanafusa 1986; Wampler 1986), robust at
   singularities of the task itself. ``projection="exact"`` gives the recursive form
   of Siciliano and Slotine (1991), ``zeta_i = zeta_{i-1} + (J_i N^A_{i-1})^# (xdot_i -
   J_i zeta_{i-1})``, which meets the lower tasks best within the null space but has
   the algorithmic singularities the SR form avoids.

   The levels and tasks are the thesis's (5.81)-(5.82): level 1 the end-effector
   position and attitude, level 2 the base position and the joint-rate regulation
   (stacked within a level, unweighted, as the thesis's objective (5.79)). The
   barriers of the QP controllers are set-based tasks ``h(q) >= 0`` above every
   level: a barrier is *active* when ``h <= h_act`` (the activation buffer) and the
   solution without it would decrease h (``J_h zeta_ref < 0``); an active barrier
   becomes the highest-priority equality task ``J_h zeta = k_s (h_act - h)`` (hold it
   at the buffer's edge, push back from inside), and the solution is recomputed.
   Moe et al. search the tree of active modes; here the active set only grows within
   a step (at most one recomputation per barrier), the common simplification.

2. **Dynamic velocity controller**: computed torque (feedback linearisation) on the
   nominal model (Fossen 2011, Ch. 12; Antonelli, *Underwater Robots*, the
   kinematic-then-dynamic scheme):

   .. math:: \tau_{cmd} = M(\theta)\,(\dot\zeta_{ref} + K_v(\zeta_{ref} - \zeta))
       + C\zeta + D\zeta + g,

   with ``zeta_ref_dot`` the backward difference of ``zeta_ref`` over one control
   period (zero on the first step) and ``K_v = velocity_gain I``.

3. **Control allocation** to thrusts and joint torques u within the box the unified
   controllers use, ``[max(-u_max, u_prev - du_max), min(u_max, u_prev + du_max)]``
   (input limit and rate bound):

   * ``"lsq"`` (default): bounded least squares (Johansen and Fossen 2013, the
     constrained least-squares allocation)
     ``min ||W (B u - tau_cmd)||^2 + r ||u||^2`` over the box, solved by
     :func:`scipy.optimize.lsq_linear` (BVLS); r (``allocation_regularization``) picks
     the least-effort input along the null space of B. The weight W is ``M^-1``
     by default (``allocation_weighting="acceleration"``: the residual measured as the
     generalised acceleration it causes) or I (``"force"``);
   * ``"saturate"``: the unconstrained least-squares allocation
     ``u = B^T (B B^T + r I)^{-1} tau_cmd`` clipped to the box (the explicit
     pseudo-inverse with saturation, Fossen 2011, Sec. 12.3).

   Whatever does not fit the box is lost in ``B u - tau_cmd``: the allocation spreads
   that error over every generalised force, with no regard for which task needed
   which, which is the mechanism the thesis's claim is about. :class:`DecoupledResult`
   reports it (``allocation_error`` ``||B u - tau_cmd||`` and ``saturated``).

References:
    S. Chiaverini, "Singularity-robust task-priority redundancy resolution for
    real-time kinematic control of robot manipulators", IEEE Trans. Robotics and
    Automation 13(3), 1997.
    B. Siciliano and J.-J. E. Slotine, "A general framework for managing multiple tasks
    in highly redundant robotic systems", ICAR 1991.
    G. Antonelli, "Stability analysis for prioritized closed-loop inverse kinematic
    algorithms for redundant robotic systems", IEEE Trans. Robotics 25(5), 2009;
    *Underwater Robots*, 3rd ed., Springer, 2014.
    S. Moe, G. Antonelli, A. R. Teel, K. Y. Pettersen and J. Schrimpf, "Set-based tasks
    within the singularity-robust multiple task-priority inverse kinematics
    framework: general formulation, stability analysis, and experimental results",
    Frontiers in Robotics and AI 3:16, 2016.
    T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, Wiley,
    2011.
    T. A. Johansen and T. I. Fossen, "Control allocation - a survey", Automatica 49(5),
    2013.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.optimize import lsq_linear

from aiauv_gym.control.barriers import Barrier
from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.controller import ControllerBase, ControlStep, ThesisTasks
from aiauv_gym.control.tasks import EqualityTask
from aiauv_gym.errors import ConfigurationError, ParameterError, check_choice
from aiauv_gym.model import AIAUV

ALLOCATIONS = ("lsq", "saturate")
PROJECTIONS = ("sr", "exact")
WEIGHTINGS = ("force", "acceleration")

#: Tolerance [N, N m] within which an allocated input counts as on its box bound.
BOUND_TOL = 1e-7


class DecoupledResult(NamedTuple):
    """What one step of the decoupled chain computed (the ``qp`` field of its step).

    The first four fields are those of
    :class:`~aiauv_gym.control.hierarchy.HierarchyResult` that the scenario runner
    and the policies read.

    Attributes:
        u: Allocated input (thrusts [N], joint torques [N m]). Shape (m,).
        status: ``"allocated"`` (``B u = tau_cmd`` within the box) or ``"saturated"``.
        rung: Always 0 (the chain has no fallback ladder).
        solve_time_s: Wall time of the three layers together [s].
        zeta_ref: Kinematic reference, base body twist and joint rates. Shape (6+n,).
        zeta_ref_dot: Its backward difference [1/s units of zeta]. Shape (6+n,).
        tau_cmd: Commanded generalised forces [N, N m]. Shape (6+n,).
        allocation_error: ``||B u - tau_cmd||`` [N, N m mixed].
        saturated: Whether a box bound (input limit or rate bound) is active at u.
        lower: Lower end of the box u was allocated in. Shape (m,).
        upper: Upper end of the box. Shape (m,).
        active_barriers: Names of the set-based tasks active in this step.
    """

    u: np.ndarray
    status: str
    rung: int
    solve_time_s: float
    zeta_ref: np.ndarray
    zeta_ref_dot: np.ndarray
    tau_cmd: np.ndarray
    allocation_error: float
    saturated: bool
    lower: np.ndarray
    upper: np.ndarray
    active_barriers: tuple[str, ...]


def damped_pinv(jac: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse ``J^T (J J^T + damping^2 I)^{-1}``. Shape (n, k).

    Args:
        jac: Task Jacobian. Shape (k, n).
        damping: mu >= 0 (0: the Moore-Penrose inverse by SVD).
    """
    if damping == 0.0:
        return np.linalg.pinv(jac, rcond=1e-10)
    k = jac.shape[0]
    gram = jac @ jac.T
    gram.flat[:: k + 1] += damping * damping
    return np.linalg.solve(gram, jac).T


def null_projector(jac: np.ndarray) -> np.ndarray:
    """``I - J^+ J``, the orthogonal projector onto the null space of J. Shape (n, n)."""
    n = jac.shape[1]
    return np.eye(n) - np.linalg.pinv(jac, rcond=1e-10) @ jac


def allocation_box(
    u_prev: np.ndarray, u_max: float | np.ndarray, du_max: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the input box ``|u| <= u_max`` within ``|u - u_prev| <= du_max``.

    The same box as :meth:`~aiauv_gym.control.hierarchy.HierarchicalQP.box`. Shapes (m,).
    """
    lo = np.minimum(np.maximum(u_prev - du_max, -u_max), u_max)
    return lo, np.minimum(np.maximum(u_prev + du_max, -u_max), u_max)


class DecoupledController(ControllerBase):
    """Kinematic task priority -> computed-torque velocity control -> allocation.

    See the module docstring for the equations. The interface is that of
    :class:`~aiauv_gym.control.controller.CLFECBFController` (``tasks``,
    ``barriers``, ``task``, ``reset``, ``u_prev``, ``check_initial_state``,
    ``compute``; the shared parts from
    :class:`~aiauv_gym.control.controller.ControllerBase`), so the scenario runner
    and the policies use either.

    Args:
        model: The vehicle model (the nominal model of the velocity controller).
        levels: Highest priority first; each a sequence of equality tasks (stacked).
        barriers: Set-based tasks, above every level when active.
        u_max: Input bound [N, N m]; default the model's input limit.
        du_max: Rate bound per control step [N, N m].
        control_period: Control period [s] (the backward difference of zeta_ref).
        task_gains: lambda_i [1/s] per task name (first-order error decay of the
            kinematic layer); tasks not named get ``default_task_gain``.
        default_task_gain: lambda of the tasks not in ``task_gains`` [1/s].
        velocity_gain: K_v of the velocity loop [1/s].
        damping: mu of the damped least-squares inverses.
        set_activation: Activation buffer h_act of the set-based tasks (units of each
            barrier's h: m, rad, or the actuation index).
        set_gain: k_s [1/s] of an active set-based task.
        allocation: ``"lsq"`` or ``"saturate"``.
        allocation_regularization: r of the allocation's ``r ||u||^2``.
        projection: ``"sr"`` (Chiaverini/Antonelli) or ``"exact"`` (Siciliano-Slotine).
        feedforward: Use the backward difference of zeta_ref in the velocity loop.
        allocation_weighting: ``"acceleration"`` (default): the residual weighted as
            ``||M^-1 (B u - tau_cmd)||``, the generalised acceleration it causes (a
            weighted least squares, Johansen and Fossen 2013, weight M^-T M^-1);
            ``"force"``: ``||B u - tau_cmd||`` as it is (newtons and newton metres
            alike: in the scenario its residual lands on the light distal links and
            the loop diverges at the first saturation, docs/controller.md).

    Raises:
        ConfigurationError: For empty levels, non-task items or an unknown mode.
        ParameterError: For non-positive gains or bounds.
    """

    def __init__(
        self,
        model: AIAUV,
        levels: Sequence[Sequence[EqualityTask]],
        barriers: Sequence[Barrier] = (),
        u_max: float | None = None,
        du_max: float = 0.1,
        control_period: float = 0.05,
        task_gains: dict[str, float] | None = None,
        default_task_gain: float = 0.5,
        velocity_gain: float = 1.0,
        damping: float = 1e-3,
        set_activation: float = 0.05,
        set_gain: float = 1.0,
        allocation: str = "lsq",
        allocation_regularization: float = 1e-8,
        projection: str = "sr",
        feedforward: bool = True,
        allocation_weighting: str = "acceleration",
    ) -> None:
        self._check_levels(levels, EqualityTask, "levels hold EqualityTask objects")
        for b in barriers:
            if not isinstance(b, Barrier):
                raise ConfigurationError(f"barriers must be Barrier objects, got {type(b)}")
        check_choice("allocation", allocation, ALLOCATIONS)
        check_choice("allocation_weighting", allocation_weighting, WEIGHTINGS)
        check_choice("projection", projection, PROJECTIONS)
        self.allocation_weighting = allocation_weighting
        self.model = model
        self.levels = [list(level) for level in levels]
        self.tasks = [t for level in self.levels for t in level]
        self.barriers = list(barriers)
        self._check_names(self.tasks, self.barriers)
        self.u_max = float(model.params.input_limit if u_max is None else u_max)
        self.du_max = float(du_max)
        self.control_period = float(control_period)
        gains = dict(task_gains or {})
        unknown = set(gains) - {t.name for t in self.tasks}
        if unknown:
            raise ConfigurationError(f"task_gains names unknown tasks {sorted(unknown)}")
        self.task_gains = {t.name: float(gains.get(t.name, default_task_gain)) for t in self.tasks}
        self.velocity_gain = float(velocity_gain)
        self.damping = float(damping)
        self.set_activation = float(set_activation)
        self.set_gain = float(set_gain)
        self.allocation_regularization = float(allocation_regularization)
        for key, value in (
            ("u_max", self.u_max),
            ("du_max", self.du_max),
            ("control_period", self.control_period),
            ("velocity_gain", self.velocity_gain),
            ("set_gain", self.set_gain),
            *((f"task_gains[{k}]", v) for k, v in self.task_gains.items()),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{key} must be positive and finite, got {value}")
        for key, value in (
            ("damping", self.damping),
            ("set_activation", self.set_activation),
            ("allocation_regularization", self.allocation_regularization),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"{key} must be >= 0 and finite, got {value}")
        self.allocation = allocation
        self.projection = projection
        self.feedforward = bool(feedforward)
        self.reset()

    # ------------------------------------------------------------ interface
    def reset(self, u0: np.ndarray | None = None) -> None:
        """Forget the previous input (the rate bound's anchor) and zeta_ref."""
        super().reset(u0)
        self._zeta_ref_prev: np.ndarray | None = None

    # ------------------------------------------------------------ layers
    def _task_rows(self, ctx: ControlContext) -> tuple[list, dict[str, float]]:
        """Per level ``(J, xdot)`` stacked over its tasks, and ``||y||`` per task."""
        rows, errors = [], {}
        zeta = ctx.zeta
        for level in self.levels:
            jacs, rates = [], []
            for task in level:
                out = task.output(ctx)
                errors[task.name] = math.sqrt(float(out.y @ out.y))
                jacs.append(out.jacobian)
                if out.y_dot is None:  # a velocity-level task, y = J zeta: ask J zeta = 0
                    rates.append(np.zeros(task.dim))
                else:  # y_dot = J zeta + c; ask y_dot = -lambda y
                    c = out.y_dot - out.jacobian @ zeta
                    rates.append(-self.task_gains[task.name] * out.y - c)
            rows.append((np.vstack(jacs), np.concatenate(rates)))
        return rows, errors

    def _priority(self, rows: list) -> np.ndarray:
        """zeta_ref of the task-priority inverse kinematics over ``rows`` (J, xdot)."""
        n = rows[0][0].shape[1]
        zeta = np.zeros(n)
        stack = np.zeros((0, n))
        for jac, rate in rows:
            proj = null_projector(stack) if stack.shape[0] else np.eye(n)
            if self.projection == "sr":
                zeta = zeta + proj @ (damped_pinv(jac, self.damping) @ rate)
            else:
                zeta = zeta + damped_pinv(jac @ proj, self.damping) @ (rate - jac @ zeta)
            stack = np.vstack([stack, jac])
        return zeta

    def kinematic_reference(
        self, ctx: ControlContext
    ) -> tuple[np.ndarray, dict[str, float], tuple[str, ...]]:
        """zeta_ref, ``||y||`` per task and the active set-based tasks at ``ctx``."""
        task_rows, errors = self._task_rows(ctx)
        cand = []  # (name, J_h row, h)
        for b in self.barriers:
            out = b.output(ctx)
            for i, name in enumerate(b.names):
                if out.h[i] <= self.set_activation:
                    cand.append((name, out.jacobian[i], float(out.h[i])))
        active: list[int] = []
        zeta = self._priority(task_rows)
        for _ in range(len(cand)):
            new = [
                k
                for k, (_, jac, _) in enumerate(cand)
                if k not in active and float(jac @ zeta) < 0.0
            ]
            if not new:
                break
            active.extend(new)
            jac_s = np.vstack([cand[k][1] for k in active])
            rate_s = np.array([self.set_gain * (self.set_activation - cand[k][2]) for k in active])
            zeta = self._priority([(jac_s, rate_s), *task_rows])
        return zeta, errors, tuple(cand[k][0] for k in active)

    def velocity_control(self, ctx: ControlContext, zeta_ref: np.ndarray) -> np.ndarray:
        """tau_cmd of the computed-torque velocity loop [N, N m]; updates zeta_ref memory."""
        if self.feedforward and self._zeta_ref_prev is not None:
            zeta_ref_dot = (zeta_ref - self._zeta_ref_prev) / self.control_period
        else:
            zeta_ref_dot = np.zeros_like(zeta_ref)
        self._zeta_ref_dot = zeta_ref_dot
        self._zeta_ref_prev = zeta_ref.copy()
        acc = zeta_ref_dot + self.velocity_gain * (zeta_ref - ctx.zeta)
        return ctx.terms.M @ acc + ctx.terms.bias

    def allocate(
        self,
        B: np.ndarray,
        tau_cmd: np.ndarray,
        u_prev: np.ndarray,
        M: np.ndarray | None = None,
    ) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
        """``(u, saturated, lo, hi)``: u in the input/rate box with ``B u ~ tau_cmd``.

        Args:
            B: Actuator matrix. Shape (6+n, m).
            tau_cmd: Commanded generalised forces. Shape (6+n,).
            u_prev: Previous input (the rate bound's anchor). Shape (m,).
            M: Mass matrix, for ``allocation_weighting="acceleration"``. Shape (6+n, 6+n).
        """
        lo, hi = allocation_box(u_prev, self.u_max, self.du_max)
        m = B.shape[1]
        r = self.allocation_regularization
        if self.allocation_weighting == "acceleration":
            if M is None:
                raise ConfigurationError("allocation_weighting 'acceleration' needs M")
            B, tau_cmd = np.linalg.solve(M, B), np.linalg.solve(M, tau_cmd)
        if self.allocation == "saturate":
            gram = B @ B.T
            gram.flat[:: gram.shape[0] + 1] += r
            u_free = B.T @ np.linalg.solve(gram, tau_cmd)
            u = np.clip(u_free, lo, hi)
            saturated = bool(np.any(u != u_free))
        else:
            A = np.vstack([B, math.sqrt(r) * np.eye(m)]) if r > 0 else B
            b = np.concatenate([tau_cmd, np.zeros(m)]) if r > 0 else tau_cmd
            res = lsq_linear(A, b, bounds=(lo, hi), method="bvls")
            u = np.clip(res.x, lo, hi)
            saturated = bool(np.any(res.active_mask != 0))
        return u, saturated, lo, hi

    def _step(self, ctx: ControlContext) -> ControlStep:
        """One step at ``ctx`` (see :meth:`ControllerBase.compute`)."""
        start = time.perf_counter()
        zeta_ref, errors, active = self.kinematic_reference(ctx)
        tau_cmd = self.velocity_control(ctx, zeta_ref)
        B = ctx.terms.B
        u, saturated, lo, hi = self.allocate(B, tau_cmd, self.u_prev, ctx.terms.M)
        elapsed = time.perf_counter() - start
        err = float(np.linalg.norm(B @ u - tau_cmd))
        result = DecoupledResult(
            u=u,
            status="saturated" if saturated else "allocated",
            rung=0,
            solve_time_s=elapsed,
            zeta_ref=zeta_ref,
            zeta_ref_dot=self._zeta_ref_dot,
            tau_cmd=tau_cmd,
            allocation_error=err,
            saturated=saturated,
            lower=lo,
            upper=hi,
            active_barriers=active,
        )
        self.u_prev = u.copy()
        return ControlStep(u, result, errors, self._barrier_values(ctx), ctx)


def decoupled_controller(model: AIAUV, tasks: ThesisTasks, **kwargs: object) -> DecoupledController:
    """The decoupled chain with the thesis's tasks and priorities (5.81)-(5.82).

    Level 1: end-effector position and attitude; level 2: base position and the
    joint-rate regulation (and the posture task if ``tasks`` has one); the barriers
    are set-based tasks above both. Keyword arguments go to
    :class:`DecoupledController`.
    """
    level1 = [tasks.ee_position, tasks.ee_attitude]
    level2: list[EqualityTask] = [tasks.base_position, tasks.joint_velocity]
    if tasks.posture is not None:
        level2.append(tasks.posture)
    return DecoupledController(model, [level1, level2], tasks.barriers, **kwargs)
