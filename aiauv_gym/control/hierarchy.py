r"""Strict-priority CLF-ECBF QP hierarchy (thesis Algorithm 1, eqs. (3.56), (3.63)-(3.68)).

Tasks are given as rows linear in the input :math:`u \in \mathbb{R}^m`:

* :class:`CLFRow` ``(a, b, weight)``: the relaxed RES-CLF condition
  :math:`a^\top u \le b + \delta` with :math:`a = L_{\bar g} V_\epsilon`,
  :math:`b = -\tfrac{\gamma}{\epsilon} V_\epsilon - L_{\bar f} V_\epsilon`, and the
  cost :math:`w\,\delta^2` (3.56b).
* :class:`BarrierRow` ``(a, b, slack_weight)``: the ECBF condition
  :math:`a^\top u \ge b` with :math:`a = \tfrac{\partial L_f^{\rho-1} h}{\partial x} g`,
  :math:`b = -L_f^{\rho} h - K_\alpha \xi` (3.56c). ``slack_weight=None`` makes it
  hard; otherwise it is soft, :math:`a^\top u \ge b - s` with cost :math:`k s^2` (3.65).

Rows are grouped into priority :class:`Level` s. Level 1 solves (3.56) with its own
rows. Level :math:`n > 1` solves (3.68): its own rows with their own slacks, plus every
row of the levels above, frozen at the previous solution :math:`u^*_{n-1}`,

.. math::

    a_i^\top u \le a_i^\top u^*_{n-1} + \tau_i \ \text{(CLF rows, 3.63)}, \qquad
    a_k^\top u \ge a_k^\top u^*_{n-1} - \tau_k \ \text{(barrier rows, 3.64)},

so a lower level never undoes what a higher level achieved. A level may also carry
its tasks' input matrices (``Level.task_rows`` :math:`T`, the stacked :math:`A_i` of
:math:`y_i^{(r)} = b_i + A_i u`): they are carried as
:math:`|T u - T u^*_{n-1}| \le \tau` row by row, so the lower levels cannot change
the higher tasks' output derivatives at all (the controller's ``preserve="outputs"``;
the scalar rows (3.63) alone only keep :math:`L_g V_i u`). The tolerance
:math:`\tau = \tau_0 (1 + |a^\top u^*_{n-1}|)`, :math:`\tau_0 =` ``carry_tol``
(default :math:`10^{-7}`), keeps :math:`u^*_{n-1}` strictly feasible for level n despite
solver round-off. Each level's solution is clipped into the input box (a change of
the order of the solver tolerance) before it is carried down.

Every level minimises :math:`u^\top H u + c^\top u + \delta^\top W \delta + s^\top K s`
(:class:`Objective` ``(H, c)``; with :math:`H = A^\top A`, :math:`c = 2A^\top b` this is
:math:`\|Au + b\|^2` up to a constant, thesis (5.79)) subject to one box that joins the
input limit and the rate limit,

.. math::

    \max(-u_{\max}, u_{\text{prev}} - \Delta u_{\max}) \le u
    \le \min(u_{\max}, u_{\text{prev}} + \Delta u_{\max}),

both sides clipped into :math:`[-u_{\max}, u_{\max}]` so the box is never empty (if
:math:`u_{\text{prev}}` lies outside the input box, the input limit wins).

The N-task controller (3.56)/(5.80) is one level holding every row:
:class:`SingleLevelQP`, or :func:`merge_levels` to build that level.

Fallback ladder (used when a QP fails: infeasible, or the solver gives up):

* rung 0: every level solved; ``u`` is the last level's solution.
* rung 1: a level :math:`n \ge 2` failed. ``u = u^*_{n-1}``, the solution of the last
  level that solved; level n and all lower levels are dropped
  (``HierarchyResult.dropped_levels``).
* rung 2: level 1 failed. Level 1 is re-solved with every hard barrier row softened
  by a slack of weight ``soften_weight`` (default :math:`10^{6}`); the slack values
  are reported under the barrier rows' names (a nonzero value is a barrier
  violation). Lower levels are then solved on top of it as usual; a failing one is
  dropped as in rung 1 and the reported rung stays 2.
* rung 3: the softened level 1 failed too. ``u`` is the last safe input
  ``u_prev`` clipped into the input box (it meets the rate bound whenever ``u_prev``
  was inside the box); all levels are dropped.

The rung, a status code and a message are in :class:`HierarchyResult`. With
``raise_on_failure=True`` the first failure raises :class:`~aiauv_gym.errors.QPError`
(with the solver status and the failed problem in ``data``) instead.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numba import njit

from aiauv_gym._validation import as_array, as_vector
from aiauv_gym.control.input_box import InputBox
from aiauv_gym.control.qp import DEFAULT_BACKEND, DenseQP, QPProblem, QPResult
from aiauv_gym.errors import ConfigurationError, InputShapeError, ParameterError, QPError

BOX_MARGIN = 1e-6

#: Modes of ``HierarchicalQP(carry_barriers=...)``.
CARRY_BARRIERS = ("value", "bound")
"""Inward margin [N or N m] of the input box handed to each level's QP."""

STATUS_SOLVED = "solved"
STATUS_DROPPED = "dropped_lower_levels"
STATUS_SOFTENED = "softened_level_1"
STATUS_HELD = "held_previous_input"


class CLFRow(NamedTuple):
    r"""Relaxed CLF row :math:`a^\top u \le b + \delta`, cost :math:`w \delta^2` (3.56b).

    Attributes:
        a: :math:`L_{\bar g} V_\epsilon`. Shape (m,).
        b: :math:`-\tfrac{\gamma}{\epsilon} V_\epsilon - L_{\bar f} V_\epsilon`.
        weight: Penalty :math:`w > 0` of the slack :math:`\delta`.
        name: Label of the slack in :attr:`HierarchyResult.slacks`.
    """

    a: np.ndarray
    b: float
    weight: float
    name: str = ""


class BarrierRow(NamedTuple):
    r"""ECBF row :math:`a^\top u \ge b` (3.56c), or :math:`a^\top u \ge b - s` when soft.

    Attributes:
        a: :math:`\tfrac{\partial L_f^{\rho-1} h}{\partial x} g(x)`. Shape (m,).
        b: :math:`-L_f^{\rho} h - K_\alpha \xi`.
        slack_weight: ``None`` for a hard row, else the penalty :math:`k > 0` of
            :math:`s`, cost :math:`k s^2`.
        name: Label of the slack in :attr:`HierarchyResult.slacks`.
    """

    a: np.ndarray
    b: float
    slack_weight: float | None = None
    name: str = ""


class Objective(NamedTuple):
    r"""Input cost :math:`u^\top H u + c^\top u` (note: no factor 1/2).

    Attributes:
        H: Positive semi-definite weight. Shape (m, m).
        c: Linear weight. Shape (m,).
    """

    H: np.ndarray
    c: np.ndarray

    @classmethod
    def from_virtual_input(cls, A: np.ndarray, b: np.ndarray) -> Objective:
        r"""Cost of :math:`\|\mu\|^2`, :math:`\mu = A u + b`, thesis (5.79).

        :math:`\|Au + b\|^2 = u^\top A^\top A u + 2 b^\top A u + b^\top b`, so
        :math:`H = A^\top A` and :math:`c = 2 A^\top b` (the constant is dropped).

        Args:
            A: Shape (k, m).
            b: Shape (k,).
        """
        A, b = np.asarray(A, dtype=np.float64), np.asarray(b, dtype=np.float64)
        return cls(A.T @ A, 2.0 * A.T @ b)


class Level(NamedTuple):
    r"""One priority level: its CLF rows and its barrier rows (any order of hard/soft).

    ``task_rows`` (optional, shape (k, m)) stacks the input matrices :math:`A_i` of the
    level's equality tasks, :math:`y_i^{(r)} = b_i + A_i u`. A hierarchy built with
    ``preserve="outputs"`` carries them to the lower levels as
    :math:`A_i u = A_i u^*` (see :class:`HierarchicalQP`); otherwise leave it ``None``.
    """

    clf_rows: Sequence[CLFRow] = ()
    barrier_rows: Sequence[BarrierRow] = ()
    task_rows: np.ndarray | None = None


class HardBarrierLevel(NamedTuple):
    r"""A level of hard barrier rows only, already stacked: :math:`a u \ge b` row by row.

    Solves exactly as a :class:`Level` of the rows ``BarrierRow(a[i], b[i])`` (no CLF
    rows, no slacks, no task rows), without building a row object per barrier (the
    safety filter's projection).

    Attributes:
        a: Row matrix. Shape (k, m).
        b: Lower bounds. Shape (k,).
        names: One label per row, or empty (then ``"barrier0"``, ``"barrier1"``, ...).
    """

    a: np.ndarray
    b: np.ndarray
    names: tuple[str, ...] = ()


class LevelShape(NamedTuple):
    """Row counts of a level, fixed when a :class:`HierarchicalQP` is built.

    ``n_task`` counts the rows of :attr:`Level.task_rows` (0 when the level hands down
    only its CLF and barrier rows); each is carried to the lower levels as two rows.
    """

    n_clf: int
    n_hard: int
    n_soft: int = 0
    n_task: int = 0

    @classmethod
    def of(cls, level: Level | HardBarrierLevel) -> LevelShape:
        """Return the shape of ``level``."""
        if isinstance(level, HardBarrierLevel):
            return cls(0, len(level.b))
        n_soft = sum(row.slack_weight is not None for row in level.barrier_rows)
        n_task = 0 if level.task_rows is None else len(level.task_rows)
        return cls(len(level.clf_rows), len(level.barrier_rows) - n_soft, n_soft, n_task)


class HierarchyResult(NamedTuple):
    r"""Outcome of one :meth:`HierarchicalQP.solve`.

    Attributes:
        u: Input to apply. Shape (m,). Always finite.
        status: ``"solved"``, ``"dropped_lower_levels"``, ``"softened_level_1"`` or
            ``"held_previous_input"`` (rungs 0-3).
        rung: Fallback rung used, 0 = nominal (see the module docstring).
        levels: Per level, its :class:`~aiauv_gym.control.qp.QPResult` (for level 1
            under rung 2, the softened re-solve) or ``None`` if it was not attempted.
        slacks: Per level, ``{name: value}`` of its CLF slacks :math:`\delta` and soft
            barrier slacks :math:`s` (empty if the level has no solution).
        solve_time_s: Wall time of the whole solve [s].
        level_times_s: Wall time of each level, assembly included [s].
        dropped_levels: Indices (0-based) of the levels whose solution is not in ``u``.
        message: Human-readable account of the fallbacks taken.
    """

    u: np.ndarray
    status: str
    rung: int
    levels: tuple[QPResult | None, ...]
    slacks: tuple[dict[str, float], ...]
    solve_time_s: float
    level_times_s: tuple[float, ...]
    dropped_levels: tuple[int, ...]
    message: str

    @property
    def fallback(self) -> int:
        """:attr:`rung` under the name of its ladder (``info["task"]["fallback"]``)."""
        return self.rung


class _Rows(NamedTuple):
    """One level's rows stacked into arrays (internal)."""

    clf_a: np.ndarray  # (nd, m)
    clf_b: np.ndarray  # (nd,)
    clf_w: np.ndarray  # (nd,)
    bar_a: np.ndarray  # (nb, m)
    bar_b: np.ndarray  # (nb,)
    bar_k: np.ndarray  # (nb,), nan for hard rows
    names: tuple[str, ...]  # nd CLF names, then nb barrier names
    task_a: np.ndarray  # (nt, m) task input matrices (empty unless preserved)


class _Box(NamedTuple):
    """Input box ``lo <= u <= hi`` (rate bound included) and the plain input limits."""

    lo: np.ndarray
    hi: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray


def merge_levels(levels: Sequence[Level]) -> Level:
    """Return one level holding every row of ``levels`` (the N-task QP (3.56)/(5.80))."""
    clf = [row for level in levels for row in level.clf_rows]
    return Level(tuple(clf), tuple(row for level in levels for row in level.barrier_rows))


def _stack(rows: Sequence, m: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Stack the ``a`` and ``b`` of ``rows`` into a (r, m) matrix and a (r,) vector."""
    if not rows:
        return np.zeros((0, m)), np.zeros(0)
    try:  # fast path: one conversion; the per-row loop below only builds the message
        a = np.array([row.a for row in rows], dtype=np.float64)
    except ValueError:
        a = None
    if a is None or a.shape != (len(rows), m):
        for i, row in enumerate(rows):
            shape = np.shape(row.a)
            if shape != (m,):
                raise InputShapeError(f"{what} row {i}: a must have shape ({m},), got {shape}")
    a = as_array(a, (len(rows), m), f"{what} rows a")
    return a, as_vector([row.b for row in rows], len(rows), f"{what} rows b")


def _weights(values: list, what: str, allow_none: bool) -> np.ndarray:
    """Return penalty weights as an array (nan for None); raise unless each is > 0."""
    if allow_none and all(v is None for v in values):  # all hard rows: the common case
        return np.full(len(values), np.nan)
    arr = np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    bad = [v for v in values if not ((v is None and allow_none) or (v is not None and v > 0))]
    if bad or np.isinf(arr).any():
        raise ParameterError(f"{what} must be positive finite numbers, got {values}")
    return arr


def _level_rows(level: Level | HardBarrierLevel, m: int, index: int) -> _Rows:
    """Validate and stack the rows of level ``index``."""
    if isinstance(level, HardBarrierLevel):
        k = len(level.b)
        bar_a = as_array(level.a, (k, m), f"level {index} barrier rows a")
        bar_b = as_vector(level.b, k, f"level {index} barrier rows b")
        names = tuple(level.names) or tuple(f"barrier{j}" for j in range(k))
        if len(names) != k:
            raise InputShapeError(f"level {index}: {len(names)} names for {k} barrier rows")
        empty = np.zeros(0)
        return _Rows(
            np.zeros((0, m)),
            empty,
            empty,
            bar_a,
            bar_b,
            np.full(k, np.nan),
            names,
            np.zeros((0, m)),
        )
    clf_a, clf_b = _stack(level.clf_rows, m, f"level {index} CLF")
    bar_a, bar_b = _stack(level.barrier_rows, m, f"level {index} barrier")
    clf_w = _weights([r.weight for r in level.clf_rows], "CLF weights", False)
    bar_k = _weights([r.slack_weight for r in level.barrier_rows], "slack weights", True)
    names = tuple(r.name or f"clf{i}" for i, r in enumerate(level.clf_rows))
    names += tuple(r.name or f"barrier{j}" for j, r in enumerate(level.barrier_rows))
    if level.task_rows is None:
        task_a = np.zeros((0, m))
    else:
        task_a = as_array(level.task_rows, (len(level.task_rows), m), f"level {index} task_rows")
    return _Rows(clf_a, clf_b, clf_w, bar_a, bar_b, bar_k, names, task_a)


def _assemble(
    rows: _Rows, soft: np.ndarray, obj: Objective, box: _Box, G: np.ndarray, h: np.ndarray
) -> QPProblem:
    r"""Build the QP of one level over :math:`z = (u, \delta, s)`.

    Rows, all in :math:`\le` form: CLF :math:`a u - \delta \le b`; barrier
    :math:`-a u \;(- s) \le -b`; carried :math:`G u \le h`. ``soft`` marks the barrier
    rows that get a slack, whose weights are ``rows.bar_k[soft]``.
    """
    # The QP sees the box shrunk by a hair (BOX_MARGIN, at most a quarter of its width)
    # so that a solver answer within its tolerance already lies inside the true box:
    # the clip afterwards is then a no-op and cannot disturb the carried rows.
    return QPProblem(
        *_assemble_kernel(
            obj.H,
            obj.c,
            rows.clf_a,
            rows.clf_b,
            rows.clf_w,
            rows.bar_a,
            rows.bar_b,
            rows.bar_k,
            soft,
            np.ascontiguousarray(G),
            h,
            box.lo,
            box.hi,
            BOX_MARGIN,
        )
    )


@njit(cache=True, nogil=True)
def _assemble_kernel(
    H, c, clf_a, clf_b, clf_w, bar_a, bar_b, bar_k, soft, G, h, lo, hi, margin
):  # pragma: no cover - compiled
    """Arrays ``(P, q, A, b, lb, ub)`` of :func:`_assemble` in one compiled pass."""
    m, nd, nb, nc = lo.shape[0], clf_b.shape[0], bar_b.shape[0], h.shape[0]
    ns = 0
    for j in range(nb):
        ns += soft[j]
    n = m + nd + ns
    P = np.zeros((n, n))
    for i in range(m):
        for j in range(m):
            P[i, j] = H[i, j] + H[j, i]
    q = np.zeros(n)
    q[:m] = c
    A = np.zeros((nd + nb + nc, n))
    b = np.empty(nd + nb + nc)
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    for i in range(nd):
        P[m + i, m + i] = 2.0 * clf_w[i]
        A[i, :m] = clf_a[i]
        A[i, m + i] = -1.0
        b[i] = clf_b[i]
    k = m + nd
    for j in range(nb):
        A[nd + j, :m] = -bar_a[j]
        b[nd + j] = -bar_b[j]
        if soft[j]:
            P[k, k] = 2.0 * bar_k[j]
            A[nd + j, k] = -1.0
            k += 1
    for i in range(nc):
        A[nd + nb + i, :m] = G[i]
        b[nd + nb + i] = h[i]
    for i in range(m):
        pad = min(margin, 0.25 * (hi[i] - lo[i]))
        lb[i] = lo[i] + pad
        ub[i] = hi[i] - pad
    return P, q, A, b, lb, ub


def _slacks(rows: _Rows, soft: np.ndarray, z: np.ndarray, m: int) -> dict[str, float]:
    """Return ``{name: value}`` of the CLF slacks and the soft barrier slacks in ``z``."""
    nd = rows.clf_b.size
    bar_names = rows.names[nd:]
    names = rows.names[:nd] + tuple(bar_names[j] for j in np.flatnonzero(soft))
    return {name: float(v) for name, v in zip(names, z[m:], strict=True)}


class HierarchicalQP:
    r"""Strict-priority sequence of CLF-ECBF QPs (Algorithm 1), one persistent QP per level.

    Args:
        n_inputs: Number of inputs m (15 for the thesis AIAUV: thrusters and joints).
        level_shapes: Row counts of each level, highest priority first (each a
            :class:`LevelShape` or an ``(n_clf, n_hard, n_soft)`` tuple).
        u_max: Input limit :math:`|u| \le u_{\max}` [N or N m]; scalar or shape (m,).
        du_max: Rate limit per control step :math:`|u - u_{\text{prev}}| \le \Delta u_{\max}`
            [N or N m]; scalar or shape (m,); ``inf`` for none.
        backend: QP backend of :class:`~aiauv_gym.control.qp.DenseQP`.
        carry_tol: Relative tolerance :math:`\tau_0` of the carried rows.
        soften_weight: Slack weight of the hard barrier rows in rung 2.
        raise_on_failure: Raise :class:`~aiauv_gym.errors.QPError` instead of falling back.
        output_tol: Absolute tolerance added to the carried ``Level.task_rows``
            (``|T u - T u*| <= tau + output_tol``); 0 keeps the outputs exactly.
        soften: Try rung 2 (level 1 with softened barriers) when level 1 fails
            (default); False goes straight to rung 3 (a caller that discards every
            answer but rung 0, like the safety filter's projection, skips that QP).
        confirm_infeasible: Passed to every level's
            :class:`~aiauv_gym.control.qp.DenseQP` (re-solve DAQP's "infeasible"
            with Clarabel).
        carry_barriers: How a level's barrier rows reach the levels below it.
            ``"value"`` (default, thesis (3.64)): at the value the level's solution
            gives them, ``a_k u >= a_k u*``; an inactive pair of opposite rows (a
            joint's lower and upper limit) then pins that joint's acceleration.
            ``"bound"``: at their own bound where ``u*`` meets it, ``a_k u >= b_k``,
            and at ``a_k u*`` only where ``u*`` needed a slack (the hierarchical QPs
            of Kanoun et al. 2011 and Escande et al. 2014: a lower level keeps a
            higher level's inequalities, not the point it chose inside them).
            ``ConfigurationError`` for anything else.

    Raises:
        ConfigurationError: For no levels, negative row counts or an unknown
            ``carry_barriers``.
        ParameterError: For a bad ``u_max``, ``du_max``, ``carry_tol`` or ``soften_weight``.
        InputShapeError: If ``u_max`` or ``du_max`` has the wrong shape.
    """

    def __init__(
        self,
        n_inputs: int,
        level_shapes: Sequence[LevelShape | tuple[int, ...]],
        u_max: float | np.ndarray,
        du_max: float | np.ndarray = np.inf,
        *,
        backend: str = DEFAULT_BACKEND,
        carry_tol: float = 1e-7,
        soften_weight: float = 1e6,
        raise_on_failure: bool = False,
        output_tol: float = 0.0,
        soften: bool = True,
        confirm_infeasible: bool = True,
        carry_barriers: str = "value",
    ):
        if carry_barriers not in CARRY_BARRIERS:
            raise ConfigurationError(
                f"carry_barriers must be one of {CARRY_BARRIERS}, got {carry_barriers!r}"
            )
        self.carry_barriers = carry_barriers
        self.m = int(n_inputs)
        self.shapes = tuple(LevelShape(*map(int, s)) for s in level_shapes)
        if self.m < 1 or not self.shapes or any(min(s) < 0 for s in self.shapes):
            raise ConfigurationError(
                f"need n_inputs >= 1 and >= 1 level of row counts >= 0, "
                f"got {n_inputs}, {level_shapes}"
            )
        self.u_max = self._limit(u_max, "u_max")
        self.du_max = self._limit(du_max, "du_max")
        if not (carry_tol >= 0 and soften_weight > 0 and np.isfinite(soften_weight)):
            raise ParameterError("carry_tol must be >= 0 and soften_weight positive finite")
        self.carry_tol, self.soften_weight = float(carry_tol), float(soften_weight)
        if not (output_tol >= 0 and np.isfinite(output_tol)):
            raise ParameterError(f"output_tol must be >= 0 and finite, got {output_tol}")
        self.output_tol = float(output_tol)
        self.raise_on_failure, self.backend = bool(raise_on_failure), backend
        self.soften, self.confirm_infeasible = bool(soften), bool(confirm_infeasible)
        self._qps = [
            DenseQP(*self._size(k), backend=backend, confirm_infeasible=self.confirm_infeasible)
            for k in range(len(self.shapes))
        ]
        self._soft_qp: DenseQP | None = None

    def _limit(self, value: float | np.ndarray, name: str) -> np.ndarray:
        """Return a limit as a shape (m,) array of values >= 0 (inf allowed)."""
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(self.m, float(arr))
        if arr.shape != (self.m,):
            raise InputShapeError(f"{name} must be a scalar or shape ({self.m},), got {arr.shape}")
        if np.any(np.isnan(arr)) or np.any(arr < 0):
            raise ParameterError(f"{name} must be >= 0 (inf allowed), got {arr}")
        return arr

    def _size(self, k: int) -> tuple[int, int]:
        """Return (n_var, n_ineq) of level ``k``'s QP."""
        s = self.shapes[k]
        carried = sum(p.n_clf + p.n_hard + p.n_soft + 2 * p.n_task for p in self.shapes[:k])
        return self.m + s.n_clf + s.n_soft, s.n_clf + s.n_hard + s.n_soft + carried

    @property
    def n_levels(self) -> int:
        """Number of priority levels."""
        return len(self.shapes)

    def box(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(lo, hi)`` of the joint input and rate box around ``u_prev``. Shapes (m,)."""
        return InputBox(self.u_max, self.du_max).bounds(u_prev)

    def solve(
        self,
        levels: Sequence[Level | HardBarrierLevel],
        objective: Objective | Sequence[Objective],
        u_prev: object,
    ) -> HierarchyResult:
        """Run Algorithm 1 with the fallback ladder of the module docstring.

        Args:
            levels: The levels, highest priority first, with the row counts given
                at construction (a :class:`HardBarrierLevel` counts as a
                :class:`Level` of its hard barrier rows).
            objective: The input cost, shared by every level, or one per level.
            u_prev: Input applied at the previous step [N or N m]. Shape (m,).

        Returns:
            The input and a full account of every level.

        Raises:
            ConfigurationError: If the number of levels or of rows per level differs
                from the construction.
            InputShapeError: For a row, objective or ``u_prev`` of the wrong shape.
            NonFiniteError: For NaN/inf data.
            ParameterError: For a non-positive weight.
            QPError: On a failure when ``raise_on_failure`` is True.
        """
        start = time.perf_counter()
        rows = self._validate_levels(levels)
        objs = self._objectives(objective)
        u_prev = as_vector(u_prev, self.m, "u_prev")
        box = _Box(*self.box(u_prev), -self.u_max, self.u_max)
        return _Run(self, rows, objs, box, u_prev).execute(start)

    def solve_hard_level(
        self, a: object, b: object, objective: Objective, u_prev: object
    ) -> tuple[np.ndarray | None, str]:
        """The input of ``solve([HardBarrierLevel(a, b)], objective, u_prev)``, nothing else.

        For a hierarchy of one level of hard barrier rows built with ``soften=False``
        (the safety filter's projection), without the account of :class:`HierarchyResult`:
        the same QP, the same solver call, the same clipped input bit for bit when
        :meth:`solve` ends at rung 0, else ``None``.

        Returns:
            ``(u, status)``: ``u`` (shape (m,)) and ``"solved"``, or ``None`` and
            ``"held_previous_input"`` (the status :meth:`solve` reports then).

        Raises:
            ConfigurationError: If the hierarchy is not one level of ``len(b)`` hard rows
                without softening.
            InputShapeError, NonFiniteError: As :meth:`solve`.
            QPError: On a failure when ``raise_on_failure`` is True.
        """
        k = len(b)
        if self.n_levels != 1 or self.soften or self.shapes[0] != LevelShape(0, k):
            raise ConfigurationError(
                "solve_hard_level needs one level of hard rows, soften=False and "
                f"{self.shapes} == ({LevelShape(0, k)},)"
            )
        rows = _level_rows(HardBarrierLevel(a, b, ("",) * k), self.m, 0)
        obj = self._objectives(objective)[0]
        u_prev = as_vector(u_prev, self.m, "u_prev")
        lo, hi = self.box(u_prev)
        box = _Box(lo, hi, -self.u_max, self.u_max)
        soft = np.zeros(k, dtype=bool)
        problem = _assemble(rows, soft, obj, box, np.zeros((0, self.m)), np.zeros(0))
        res = self._qps[0].solve_problem(problem, check=False)
        if not res.solved:
            if self.raise_on_failure:
                data = {"level": 0, "softened": False, "result": res, "problem": problem}
                raise QPError("hierarchical QP: level 1 failed", res.status, data)
            return None, STATUS_HELD
        return np.minimum(np.maximum(res.z[: self.m], lo), hi), STATUS_SOLVED

    def _validate_levels(self, levels: Sequence[Level | HardBarrierLevel]) -> list[_Rows]:
        """Check the level count and row counts; return the stacked rows."""
        if len(levels) != self.n_levels:
            raise ConfigurationError(f"expected {self.n_levels} levels, got {len(levels)}")
        for k, level in enumerate(levels):
            if LevelShape.of(level) != self.shapes[k]:
                raise ConfigurationError(
                    f"level {k} was built with {self.shapes[k]} rows, got {LevelShape.of(level)}"
                )
        return [_level_rows(level, self.m, k) for k, level in enumerate(levels)]

    def _objectives(self, objective: Objective | Sequence[Objective]) -> list[Objective]:
        """Return one validated objective per level."""
        objs = [objective] * self.n_levels if isinstance(objective, Objective) else objective
        if len(objs) != self.n_levels:
            raise ConfigurationError(f"expected 1 or {self.n_levels} objectives, got {len(objs)}")
        return [
            Objective(as_array(o.H, (self.m, self.m), "H"), as_vector(o.c, self.m, "c"))
            for o in objs
        ]

    def reset(self) -> None:
        """Forget the warm starts of every level's QP (a solve then depends on its data only)."""
        for qp in self._qps:
            qp.reset()
        if self._soft_qp is not None:
            self._soft_qp.reset()

    def _softened_qp(self) -> DenseQP:
        """Return the persistent QP of rung 2 (level 1 with every barrier row soft)."""
        if self._soft_qp is None:
            s = self.shapes[0]
            n_bar = s.n_hard + s.n_soft
            self._soft_qp = DenseQP(
                self.m + s.n_clf + n_bar,
                s.n_clf + n_bar,
                self.backend,
                confirm_infeasible=self.confirm_infeasible,
            )
        return self._soft_qp


class _Run:
    """State of one :meth:`HierarchicalQP.solve` call (internal)."""

    def __init__(
        self,
        hqp: HierarchicalQP,
        rows: list[_Rows],
        objs: list[Objective],
        box: _Box,
        u_prev: np.ndarray,
    ):
        self.hqp, self.rows, self.objs, self.box, self.u_prev = hqp, rows, objs, box, u_prev
        n = hqp.n_levels
        self.results: list[QPResult | None] = [None] * n
        self.slacks: list[dict[str, float]] = [{} for _ in range(n)]
        self.times = [0.0] * n
        self.G = np.zeros((0, hqp.m))
        self.extra = np.zeros(0)  # absolute tolerance added per carried row
        self.bounds = np.zeros(0)  # carry_barriers="bound": floor of G u* per carried row
        self.notes: list[str] = []

    def _solve_level(self, k: int, u_last: np.ndarray | None, soften: bool) -> np.ndarray | None:
        """Solve level ``k``; return its clipped input or None on failure."""
        t0 = time.perf_counter()
        rows = self.rows[k]
        if soften:
            rows = rows._replace(
                bar_k=np.where(np.isnan(rows.bar_k), self.hqp.soften_weight, rows.bar_k)
            )
        soft = ~np.isnan(rows.bar_k)
        h = np.zeros(0) if u_last is None else self._carried_rhs(u_last)
        problem = _assemble(rows, soft, self.objs[k], self.box, self.G, h)
        qp = self.hqp._softened_qp() if soften else self.hqp._qps[k]
        res = qp.solve_problem(problem, check=False)
        self.results[k] = res
        self.times[k] += time.perf_counter() - t0
        if not res.solved:
            self._maybe_raise(k, res, problem, soften)
            return None
        self.slacks[k] = _slacks(rows, soft, res.z, self.hqp.m)
        return np.minimum(np.maximum(res.z[: self.hqp.m], self.box.lo), self.box.hi)

    def _carried_rhs(self, u_last: np.ndarray) -> np.ndarray:
        r"""Right-hand side :math:`G u^*_{n-1} + \tau` of the carried rows (3.63)-(3.64).

        With ``carry_barriers="bound"`` a barrier row's is ``max(-b_k, -a_k u*)``
        instead of ``-a_k u*`` (the row's own bound where u* meets it).
        """
        g = self.G @ u_last
        if self.bounds.size:
            g = np.maximum(g, self.bounds)
        return g + self.hqp.carry_tol * (1.0 + np.abs(g)) + self.extra

    def _carry(self, k: int) -> None:
        r"""Append level ``k``'s rows, in :math:`\le` form, to the carried matrix G."""
        r = self.rows[k]
        self.G = np.vstack([self.G, r.clf_a, -r.bar_a, r.task_a, -r.task_a])
        if self.hqp.carry_barriers == "bound":  # -inf: no floor (CLF and output rows)
            nc, nt = r.clf_b.size, 2 * r.task_a.shape[0]
            self.bounds = np.concatenate([self.bounds, np.full(nc, -np.inf), -r.bar_b])
            self.bounds = np.concatenate([self.bounds, np.full(nt, -np.inf)])
        n_rows, n_out = r.clf_b.size + r.bar_b.size, 2 * r.task_a.shape[0]
        extra = np.concatenate([np.zeros(n_rows), np.full(n_out, self.hqp.output_tol)])
        self.extra = np.concatenate([self.extra, extra])

    def _maybe_raise(self, k: int, res: QPResult, problem: QPProblem, soften: bool) -> None:
        """Raise QPError for a failed level when the hierarchy is set to."""
        if self.hqp.raise_on_failure:
            what = "softened level 1" if soften else f"level {k + 1}"
            data = {"level": k, "softened": soften, "result": res, "problem": problem}
            raise QPError(f"hierarchical QP: {what} failed", res.status, data)

    def execute(self, start: float) -> HierarchyResult:
        """Solve the levels in order, walking down the fallback ladder as needed."""
        u, rung = self._solve_level(0, None, soften=False), 0
        if u is None and self.hqp.soften:
            self.notes.append(f"level 1 failed ({self.results[0].status}); softened barriers")
            u, rung = self._solve_level(0, None, soften=True), 2
        if u is None:
            self.notes.append(f"softened level 1 failed ({self.results[0].status})")
            held = np.clip(self.u_prev, self.box.u_min, self.box.u_max)
            return self._result(held, 3, STATUS_HELD, tuple(range(self.hqp.n_levels)), start)
        if self.hqp.n_levels > 1:
            self._carry(0)
        for k in range(1, self.hqp.n_levels):
            u_k = self._solve_level(k, u, soften=False)
            if u_k is None:
                self.notes.append(
                    f"level {k + 1} failed ({self.results[k].status}); kept level {k} solution"
                )
                dropped = tuple(range(k, self.hqp.n_levels))
                return self._result(u, max(rung, 1), _STATUS[max(rung, 1)], dropped, start)
            u = u_k
            if k + 1 < self.hqp.n_levels:
                self._carry(k)
        return self._result(u, rung, _STATUS[rung], (), start)

    def _result(
        self, u: np.ndarray, rung: int, status: str, dropped: tuple[int, ...], start: float
    ) -> HierarchyResult:
        """Package the outcome."""
        return HierarchyResult(
            u=u,
            status=status,
            rung=rung,
            levels=tuple(self.results),
            slacks=tuple(self.slacks),
            solve_time_s=time.perf_counter() - start,
            level_times_s=tuple(self.times),
            dropped_levels=dropped,
            message="; ".join(self.notes) or "all levels solved",
        )


_STATUS = {0: STATUS_SOLVED, 1: STATUS_DROPPED, 2: STATUS_SOFTENED, 3: STATUS_HELD}


class SingleLevelQP(HierarchicalQP):
    """The N-task CLF-ECBF QP (3.56)/(5.80): one level holding every row (soft priority).

    Args:
        n_inputs: Number of inputs m.
        shape: Row counts of the single level.
        u_max: Input limit, as in :class:`HierarchicalQP`.
        du_max: Rate limit per step, as in :class:`HierarchicalQP`.
        **kwargs: Other :class:`HierarchicalQP` options.
    """

    def __init__(
        self, n_inputs: int, shape: LevelShape | tuple[int, ...], u_max, du_max=np.inf, **kwargs
    ):
        super().__init__(n_inputs, [shape], u_max, du_max, **kwargs)

    def solve(
        self,
        level: Level | HardBarrierLevel | Sequence[Level],
        objective: Objective,
        u_prev: object,
    ):
        """Solve the single QP; ``level`` may be one level or a list of :class:`Level` to merge."""
        single = isinstance(level, (Level, HardBarrierLevel))
        merged = level if single else merge_levels(level)
        return super().solve([merged], objective, u_prev)
