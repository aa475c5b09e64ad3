r"""Dense quadratic programs: the one place where QPs are assembled and solved.

Every QP of the controller is written in one form over a small dense decision
vector :math:`z \in \mathbb{R}^n` (about 15-25 variables, 20-40 rows):

.. math::

    \min_z \; \tfrac12 z^\top P z + q^\top z
    \quad \text{s.t.} \quad A z \le b, \quad lb \le z \le ub,

with :math:`P \succeq 0` symmetric (only its symmetric part is used). Bounds may
be :math:`\pm\infty` (a free variable); every other entry must be finite.

Other modules hand this module a :class:`QPProblem` (or its arrays) and get a
:class:`QPResult` back, which always carries a status: a failed solve gives
``solved=False`` and ``z=None``, never NaNs and never an exception from inside
the solver.

Backends of :class:`DenseQP` (one persistent solver per problem size):

* ``"clarabel"``: a Clarabel interior-point solver kept alive between calls.
  The sparsity patterns are fixed at construction (the upper triangle of
  :math:`P` and all of :math:`A` are treated as dense, the bounds as two
  identity blocks), so each step only calls ``DefaultSolver.update`` with new
  values (``presolve_enable``, ``chordal_decomposition_enable`` and
  ``input_sparse_dropzeros`` are switched off, as data updates require). If an
  update is refused, or after a failed solve, the solver is rebuilt.
* ``"daqp"``: a warm-started ``daqp.Model`` (dual active set). Its exit flag is
  checked together with finiteness and the constraint violation of the answer;
  on any non-optimal outcome the same problem is re-solved by the Clarabel
  backend, and the result says ``backend="daqp->clarabel"``. This guards against
  the rare degenerate QP that DAQP wrongly declares infeasible.

Solver answers are accepted only if finite and within :data:`FEASIBILITY_TOL` in
:meth:`QPProblem.scaled_violation` (rows scaled by :math:`1 + |b_i|`); Clarabel runs
with tolerances :data:`CLARABEL_TOL` = 1e-9, because the hierarchy's carried rows
have right-hand sides of order 1e3 and leave a very thin feasible set.

Choice of the default: on random feasible QPs of the thesis's size and on the
two-level hierarchy (5.81)-(5.82), warm-started DAQP is several times faster than
Clarabel kept persistent and far faster than cvxpy, at least as accurate, and
backed by Clarabel when its exit flag is not optimal, so ``"daqp"`` is
:data:`DEFAULT_BACKEND` (the measurements, with their command
``python benchmarks/bench_qp.py``, are in ``docs/benchmarks.md``).

:func:`solve_with_cvxpy` is the readable reference (the oracle of the tests and
benchmarks) and :class:`CvxpyParamQP` its persistent, Parameter-based variant.
"""

from __future__ import annotations

import time
from typing import Literal, NamedTuple

import clarabel
import cvxpy as cp
import daqp
import numpy as np
import scipy.sparse as sp
from numba import njit

from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError

Backend = Literal["clarabel", "daqp"]
BACKENDS: tuple[str, ...] = ("clarabel", "daqp")
DEFAULT_BACKEND: Backend = "daqp"
FEASIBILITY_TOL = 1e-6
"""Largest :meth:`QPProblem.scaled_violation` accepted from a solver answer."""
CLARABEL_TOL = 1e-9
"""Clarabel's ``tol_feas``, ``tol_gap_abs`` and ``tol_gap_rel`` (its defaults are 1e-8)."""

_DAQP_INF = 1e30
_DAQP_FLAGS = {
    1: "optimal",
    2: "soft_optimal",
    3: "optimal_inexact",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "overdetermined_initial",
    -7: "time_limit",
}


class QPProblem(NamedTuple):
    r"""Data of the QP :math:`\min \tfrac12 z^\top P z + q^\top z`, :math:`Az \le b`, box.

    Attributes:
        P: Symmetric positive semi-definite cost matrix. Shape (n, n).
        q: Linear cost. Shape (n,).
        A: Inequality matrix. Shape (m, n); m may be 0.
        b: Inequality right-hand side. Shape (m,).
        lb: Lower bounds, ``-inf`` for none. Shape (n,).
        ub: Upper bounds, ``+inf`` for none. Shape (n,).
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray

    @property
    def n_var(self) -> int:
        """Number of decision variables n."""
        return self.q.shape[0]

    @property
    def n_ineq(self) -> int:
        """Number of general inequality rows m."""
        return self.b.shape[0]

    def objective(self, z: np.ndarray) -> float:
        r"""Cost :math:`\tfrac12 z^\top P z + q^\top z` at ``z`` (shape (n,))."""
        return float(0.5 * z @ self.P @ z + self.q @ z)

    def violation(self, z: np.ndarray) -> float:
        """Largest absolute constraint violation at ``z`` (0 when feasible), units of ``b``."""
        worst = max(0.0, float(np.max(self.lb - z)), float(np.max(z - self.ub)))
        if self.n_ineq:
            worst = max(worst, float(np.max(self.A @ z - self.b)))
        return worst

    def scaled_violation(self, z: np.ndarray) -> float:
        r"""Largest violation at ``z`` with each row scaled by its right-hand side.

        .. math::

            \max\Big(0,\ \max_i \frac{(Az - b)_i}{1 + |b_i|},\
            \max_j \frac{lb_j - z_j}{1 + |lb_j|},\ \max_j \frac{z_j - ub_j}{1 + |ub_j|}\Big)

        (infinite bounds never count). This is the measure solver answers are
        accepted by: a carried hierarchy row :math:`a^\top u \le a^\top u^*` with
        :math:`|a^\top u^*| \sim 10^3` is met to the solver's relative accuracy.
        """
        z = np.ascontiguousarray(z, dtype=np.float64)
        return _scaled_violation(self.A, self.b, self.lb, self.ub, z)


class QPResult(NamedTuple):
    """Outcome of one QP solve.

    Attributes:
        z: Minimiser, shape (n,), or ``None`` when ``solved`` is False.
        status: Status string of the solver that produced the answer
            (Clarabel's ``"Solved"``, ``"PrimalInfeasible"``, ...; DAQP's
            ``"optimal"``; cvxpy's ``"optimal"``, ``"infeasible"``, ...).
        solved: True when ``z`` is an optimal, feasible, finite answer.
        solve_time_s: Wall time of the solve [s], data packing included.
        iterations: Solver iterations (-1 when unknown).
        objective: Cost at ``z``; ``inf`` when not solved.
        backend: Which solver answered: ``"clarabel"``, ``"daqp"``,
            ``"daqp->clarabel"`` (DAQP failed, Clarabel re-solved) or
            ``"cvxpy:<SOLVER>"``.
        detail: Extra information, e.g. the DAQP exit flag that caused a fallback.
    """

    z: np.ndarray | None
    status: str
    solved: bool
    solve_time_s: float
    iterations: int
    objective: float
    backend: str
    detail: str = ""


def _finite(value: object, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of ``shape`` (a vector if None)."""
    arr = np.asarray(value, dtype=np.float64)
    if (arr.ndim != 1) if shape is None else (arr.shape != shape):
        expected = "a vector" if shape is None else f"shape {shape}"
        raise InputShapeError(f"{name} must have {expected}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} contains NaN or infinite entries")
    return arr


def _bounds(value: object, n: int, name: str, default: float) -> np.ndarray:
    """Return a bound vector of shape (n,) that may hold infinities but no NaN."""
    if value is None:
        return np.full(n, default)
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise InputShapeError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    if np.isnan(arr).any():
        raise NonFiniteError(f"{name} contains NaN entries")
    return arr


def make_problem(
    P: object,
    q: object,
    A: object,
    b: object,
    lb: object = None,
    ub: object = None,
) -> QPProblem:
    """Validate QP data and return it as a :class:`QPProblem` of float64 arrays.

    The cost matrix is replaced by its symmetric part :math:`(P + P^T)/2`.

    Args:
        P: Cost matrix. Shape (n, n).
        q: Linear cost. Shape (n,); n is taken from it.
        A: Inequality matrix. Shape (m, n).
        b: Right-hand side. Shape (m,); m is taken from it.
        lb: Lower bounds, shape (n,) or a scalar, ``-inf`` allowed; ``None`` for none.
        ub: Upper bounds, shape (n,) or a scalar, ``+inf`` allowed; ``None`` for none.

    Raises:
        InputShapeError: If a shape does not match; the message names the argument.
        NonFiniteError: If P, q, A or b hold NaN/inf, or a bound holds NaN.
        ConfigurationError: If some ``lb > ub`` (an empty box).
    """
    q_arr = _finite(q, None, "q")
    b_arr = _finite(b, None, "b")
    n, m = q_arr.shape[0], b_arr.shape[0]
    P_arr, A_arr = _finite(P, (n, n), "P"), _finite(A, (m, n), "A")
    lb_arr = _bounds(lb, n, "lb", -np.inf)
    ub_arr = _bounds(ub, n, "ub", np.inf)
    if (lb_arr > ub_arr).any():
        bad = np.flatnonzero(lb_arr > ub_arr)
        raise ConfigurationError(f"lb must be <= ub; violated at indices {bad.tolist()}")
    return QPProblem(0.5 * (P_arr + P_arr.T), q_arr, A_arr, b_arr, lb_arr, ub_arr)


@njit(cache=True, nogil=True)
def _scaled_violation(A, b, lb, ub, z) -> float:  # pragma: no cover - compiled
    """Kernel of :meth:`QPProblem.scaled_violation` (one pass, no temporaries)."""
    worst = 0.0
    for i in range(b.shape[0]):
        r = -b[i]
        for j in range(z.shape[0]):
            r += A[i, j] * z[j]
        r /= 1.0 + abs(b[i])
        if r > worst:
            worst = r
    for j in range(z.shape[0]):
        if z[j] < lb[j]:  # never true for lb = -inf
            r = (lb[j] - z[j]) / (1.0 + abs(lb[j]))
        elif z[j] > ub[j]:
            r = (z[j] - ub[j]) / (1.0 + abs(ub[j]))
        else:
            continue
        if r > worst:
            worst = r
    return worst


def _accept(problem: QPProblem, z: np.ndarray | None, tol: float) -> bool:
    """Return True when ``z`` is finite and its scaled violation is at most ``tol``."""
    if z is None or z.shape != (problem.n_var,) or not np.isfinite(z).all():
        return False
    return problem.scaled_violation(z) <= tol


def _failed(status: str, elapsed: float, iterations: int, backend: str, detail: str) -> QPResult:
    """Return the :class:`QPResult` of a solve that produced no usable answer."""
    return QPResult(None, status, False, elapsed, iterations, float("inf"), backend, detail)


class _ClarabelBackend:
    """Persistent Clarabel solver with fixed dense patterns; see the module docstring."""

    name = "clarabel"

    def __init__(self, n_var: int, n_ineq: int, feas_tol: float, settings: dict | None):
        self._n, self._m, self._tol = n_var, n_ineq, feas_tol
        cols = np.concatenate([np.full(j + 1, j) for j in range(n_var)])
        rows = np.concatenate([np.arange(j + 1) for j in range(n_var)])
        self._p_rows, self._p_cols = rows, cols
        self._p_indptr = np.r_[0, np.cumsum(np.arange(1, n_var + 1))]
        # Stacked constraint matrix [A; I; -I]: column j holds A[:, j], then the
        # rows n_ineq + j (upper bound) and n_ineq + n + j (lower bound).
        self._a_indices = np.concatenate(
            [np.r_[np.arange(n_ineq), n_ineq + j, n_ineq + n_var + j] for j in range(n_var)]
        )
        self._a_indptr = np.arange(n_var + 1) * (n_ineq + 2)
        self._cones = [clarabel.NonnegativeConeT(n_ineq + 2 * n_var)]
        self._settings = self._make_settings(settings or {})
        self._solver: clarabel.DefaultSolver | None = None

    def reset(self) -> None:
        """Forget the solver state: the next solve builds a fresh one."""
        self._solver = None

    @staticmethod
    def _make_settings(overrides: dict) -> clarabel.DefaultSettings:
        """Return settings that allow data updates, with ``overrides`` applied."""
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.chordal_decomposition_enable = False
        settings.input_sparse_dropzeros = False
        settings.tol_feas = settings.tol_gap_abs = settings.tol_gap_rel = CLARABEL_TOL
        for key, value in overrides.items():
            if not hasattr(settings, key):
                raise ConfigurationError(f"unknown Clarabel setting {key!r}")
            setattr(settings, key, value)
        return settings

    def _pack(self, pr: QPProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the nonzero values of triu(P), of [A; I; -I] and the stacked rhs.

        An infinite bound becomes the always-true row ``0 * z <= 1`` so the
        pattern never changes.
        """
        fin_ub, fin_lb = np.isfinite(pr.ub), np.isfinite(pr.lb)
        a_val = np.empty((self._n, self._m + 2))
        a_val[:, : self._m] = pr.A.T
        a_val[:, self._m] = fin_ub
        a_val[:, self._m + 1] = -1.0 * fin_lb
        rhs = np.concatenate([pr.b, np.where(fin_ub, pr.ub, 1.0), np.where(fin_lb, -pr.lb, 1.0)])
        return pr.P[self._p_rows, self._p_cols], a_val.ravel(), rhs

    def _build(self, p_val: np.ndarray, q: np.ndarray, a_val: np.ndarray, rhs: np.ndarray):
        """Create a fresh solver from packed values."""
        n, rows = self._n, self._m + 2 * self._n
        P = sp.csc_matrix((p_val, self._p_rows, self._p_indptr), shape=(n, n))
        A = sp.csc_matrix((a_val, self._a_indices, self._a_indptr), shape=(rows, n))
        self._solver = clarabel.DefaultSolver(P, q, A, rhs, self._cones, self._settings)

    def solve(self, pr: QPProblem) -> QPResult:
        """Solve ``pr`` (already validated, of this backend's size)."""
        start = time.perf_counter()
        p_val, a_val, rhs = self._pack(pr)
        if self._solver is None:
            self._build(p_val, pr.q, a_val, rhs)
        else:
            try:
                self._solver.update(P=p_val, q=pr.q, A=a_val, b=rhs)
            except Exception:  # update refused: rebuild with the same data
                self._build(p_val, pr.q, a_val, rhs)
        sol = self._solver.solve()
        elapsed = time.perf_counter() - start
        status, z = str(sol.status), np.asarray(sol.x, dtype=np.float64)
        ok = status in ("Solved", "AlmostSolved") and _accept(pr, z, self._tol)
        if not ok:
            self._solver = None  # start clean next time
            return _failed(status, elapsed, sol.iterations, self.name, "")
        return QPResult(z, status, True, elapsed, sol.iterations, pr.objective(z), self.name)


class _DaqpBackend:
    """Warm-started DAQP with exit-flag check and Clarabel fallback."""

    name = "daqp"

    def __init__(
        self,
        n_var: int,
        n_ineq: int,
        feas_tol: float,
        fallback: _ClarabelBackend,
        confirm_infeasible: bool = True,
    ):
        self._tol = feas_tol
        self._fallback = fallback
        self._confirm_infeasible = confirm_infeasible
        self._model = daqp.Model()
        self._ready = False
        self._lower_rows = np.full(n_ineq, -_DAQP_INF)

    def reset(self) -> None:
        """Forget the warm start: the next solve sets the model up cold."""
        self._ready = False
        self._fallback.reset()

    def _run(self, pr: QPProblem) -> tuple[np.ndarray, int, int]:
        """Set up or update the DAQP model with ``pr`` and solve; return (x, flag, iterations)."""
        bu = np.concatenate([np.minimum(pr.ub, _DAQP_INF), pr.b])
        bl = np.concatenate([np.maximum(pr.lb, -_DAQP_INF), self._lower_rows])
        if self._ready:
            self._model.update(H=pr.P, f=pr.q, A=pr.A, bupper=bu, blower=bl)
        else:
            setup_flag, _ = self._model.setup(pr.P, pr.q, pr.A, bu, bl)
            if setup_flag < 0:
                return np.empty(0), int(setup_flag), 0
            self._ready = True
        x, _, flag, info = self._model.solve()
        return np.asarray(x, dtype=np.float64), int(flag), int(info["iterations"])

    def solve(self, pr: QPProblem) -> QPResult:
        """Solve ``pr`` with DAQP; re-solve with Clarabel unless DAQP is optimal and feasible."""
        start = time.perf_counter()
        z, flag, iterations = self._run(pr)
        elapsed = time.perf_counter() - start
        flag_name = _DAQP_FLAGS.get(flag, f"exitflag {flag}")
        if flag == 1 and _accept(pr, z, self._tol):
            return QPResult(z, flag_name, True, elapsed, iterations, pr.objective(z), self.name)
        self._ready = False  # cold start next time: the working set may be bad
        if flag == -1 and not self._confirm_infeasible:
            return _failed(flag_name, elapsed, iterations, self.name, "daqp: infeasible")
        res = self._fallback.solve(pr)
        detail = f"daqp {flag_name} (flag {flag}, {iterations} iterations)"
        return res._replace(
            backend="daqp->clarabel", solve_time_s=elapsed + res.solve_time_s, detail=detail
        )


class DenseQP:
    """Persistent solver for dense QPs of one fixed size (see the module docstring).

    Args:
        n_var: Number of decision variables n (>= 1).
        n_ineq: Number of general inequality rows m (>= 0).
        backend: ``"daqp"`` (default, with Clarabel fallback) or ``"clarabel"``.
        feas_tol: Largest :meth:`QPProblem.scaled_violation` accepted from a solver answer.
        clarabel_settings: Extra ``clarabel.DefaultSettings`` attributes to set.
        confirm_infeasible: With ``"daqp"``, re-solve with Clarabel also when DAQP
            reports the QP infeasible (default). False takes DAQP's word for it: for
            callers to whom an infeasible QP only means "no candidate" (the safety
            filter's projection), saving the Clarabel solve (about 0.5 ms).

    Raises:
        ConfigurationError: For a bad size, backend name or Clarabel setting.
    """

    def __init__(
        self,
        n_var: int,
        n_ineq: int,
        backend: str = DEFAULT_BACKEND,
        *,
        feas_tol: float = FEASIBILITY_TOL,
        clarabel_settings: dict | None = None,
        confirm_infeasible: bool = True,
    ):
        if int(n_var) < 1 or int(n_ineq) < 0:
            raise ConfigurationError(f"need n_var >= 1 and n_ineq >= 0, got {n_var}, {n_ineq}")
        if backend not in BACKENDS:
            raise ConfigurationError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.n_var, self.n_ineq, self.backend = int(n_var), int(n_ineq), backend
        clar = _ClarabelBackend(self.n_var, self.n_ineq, feas_tol, clarabel_settings)
        self._impl = (
            clar
            if backend == "clarabel"
            else _DaqpBackend(n_var, n_ineq, feas_tol, clar, bool(confirm_infeasible))
        )

    def reset(self) -> None:
        """Forget every warm start, so the next answer does not depend on earlier solves."""
        self._impl.reset()

    def solve(
        self,
        P: object,
        q: object,
        A: object,
        b: object,
        lb: object = None,
        ub: object = None,
    ) -> QPResult:
        """Validate the data (see :func:`make_problem`) and solve the QP.

        Raises:
            InputShapeError: If the sizes differ from this solver's (n_var, n_ineq).
            NonFiniteError: For NaN/inf data.
        """
        return self._impl.solve(self._check_size(make_problem(P, q, A, b, lb, ub)))

    def solve_problem(self, problem: QPProblem, *, check: bool = True) -> QPResult:
        """Solve an already built :class:`QPProblem`.

        Args:
            problem: The QP, of size (n_var, n_ineq).
            check: Validate it first (as :func:`make_problem` does); pass False
                only for data assembled and checked by the caller (the hierarchy).

        Raises:
            InputShapeError: If the sizes differ from this solver's.
            NonFiniteError: For NaN/inf data.
        """
        if check:
            problem = self._check_size(make_problem(*problem))
        return self._impl.solve(problem)

    def _check_size(self, problem: QPProblem) -> QPProblem:
        """Return ``problem`` if it has this solver's size, else raise InputShapeError."""
        if problem.A.shape != (self.n_ineq, self.n_var):
            raise InputShapeError(
                f"A must have shape ({self.n_ineq}, {self.n_var}) for this DenseQP "
                f"(and q shape ({self.n_var},), b shape ({self.n_ineq},)), got {problem.A.shape}"
            )
        return problem


def solve_with_cvxpy(
    P: object,
    q: object,
    A: object,
    b: object,
    lb: object = None,
    ub: object = None,
    solver: str = "CLARABEL",
) -> QPResult:
    """Solve the QP with cvxpy, building the problem from scratch (the reference oracle).

    Args:
        P: Cost matrix. Shape (n, n).
        q: Linear cost. Shape (n,).
        A: Inequality matrix. Shape (m, n).
        b: Right-hand side. Shape (m,).
        lb: Lower bounds, shape (n,), or ``None``.
        ub: Upper bounds, shape (n,), or ``None``.
        solver: Name of the cvxpy solver.

    Returns:
        The result; ``solve_time_s`` includes cvxpy's problem compilation.
    """
    pr = make_problem(P, q, A, b, lb, ub)
    start = time.perf_counter()
    z = cp.Variable(pr.n_var)
    cons: list[cp.Constraint] = []
    if pr.n_ineq:
        cons.append(pr.A @ z <= pr.b)
    lo, hi = np.isfinite(pr.lb), np.isfinite(pr.ub)
    if lo.any():
        cons.append(z[np.flatnonzero(lo)] >= pr.lb[lo])
    if hi.any():
        cons.append(z[np.flatnonzero(hi)] <= pr.ub[hi])
    cost = 0.5 * cp.quad_form(z, cp.psd_wrap(pr.P)) + pr.q @ z
    return _run_cvxpy(cp.Problem(cp.Minimize(cost), cons), z, pr, solver, start)


def _run_cvxpy(
    prob: cp.Problem, z: cp.Variable, pr: QPProblem, solver: str, start: float
) -> QPResult:
    """Solve a cvxpy problem and wrap the outcome in a :class:`QPResult`."""
    backend = f"cvxpy:{solver}"
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError as exc:
        return _failed("solver_error", time.perf_counter() - start, -1, backend, str(exc))
    elapsed = time.perf_counter() - start
    iters = prob.solver_stats.num_iters if prob.solver_stats else None
    iters = -1 if iters is None else int(iters)
    value = None if z.value is None else np.asarray(z.value, dtype=np.float64)
    if prob.status != cp.OPTIMAL or value is None or not np.all(np.isfinite(value)):
        return _failed(str(prob.status), elapsed, iters, backend, "")
    return QPResult(value, prob.status, True, elapsed, iters, pr.objective(value), backend)


class CvxpyParamQP:
    r"""Persistent cvxpy problem built with Parameters (for benchmarks and cross-checks).

    The cost is written DPP-compliant as :math:`\tfrac12\|L z\|^2 + q^\top z`
    with :math:`L = \mathrm{diag}(\sqrt{\lambda})V^\top` from the eigen-decomposition
    :math:`P = V \mathrm{diag}(\lambda) V^\top` (negative round-off eigenvalues
    clipped to 0). Bound rows exist only for the finite bounds; the cvxpy problem is
    built on the first call and rebuilt only if the pattern of finite bounds changes.

    Args:
        n_var: Number of decision variables n.
        n_ineq: Number of inequality rows m (>= 1).
        solver: Name of the cvxpy solver.
    """

    def __init__(self, n_var: int, n_ineq: int, solver: str = "CLARABEL"):
        if int(n_var) < 1 or int(n_ineq) < 1:
            raise ConfigurationError(f"need n_var >= 1 and n_ineq >= 1, got {n_var}, {n_ineq}")
        self.n_var, self.n_ineq, self.solver = int(n_var), int(n_ineq), solver
        self._z = cp.Variable(n_var)
        self._L = cp.Parameter((n_var, n_var))
        self._q, self._b = cp.Parameter(n_var), cp.Parameter(n_ineq)
        self._A = cp.Parameter((n_ineq, n_var))
        self._pattern: tuple[bytes, bytes] | None = None

    def _build(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Build the cvxpy problem with bound rows on the indices ``lo`` and ``hi``."""
        self._lo, self._hi = np.flatnonzero(lo), np.flatnonzero(hi)
        self._lb, self._ub = cp.Parameter(self._lo.size), cp.Parameter(self._hi.size)
        cost = 0.5 * cp.sum_squares(self._L @ self._z) + self._q @ self._z
        cons = [self._A @ self._z <= self._b]
        if self._lo.size:
            cons.append(self._z[self._lo] >= self._lb)
        if self._hi.size:
            cons.append(self._z[self._hi] <= self._ub)
        self._prob = cp.Problem(cp.Minimize(cost), cons)
        self._pattern = (lo.tobytes(), hi.tobytes())

    def solve(
        self, P: object, q: object, A: object, b: object, lb: object = None, ub: object = None
    ) -> QPResult:
        """Set the Parameters from the data (see :func:`make_problem`) and solve."""
        pr = make_problem(P, q, A, b, lb, ub)
        if pr.A.shape != (self.n_ineq, self.n_var):
            expected = (self.n_ineq, self.n_var)
            raise InputShapeError(f"A must have shape {expected}, got {pr.A.shape}")
        start = time.perf_counter()
        lo, hi = np.isfinite(pr.lb), np.isfinite(pr.ub)
        if self._pattern != (lo.tobytes(), hi.tobytes()):
            self._build(lo, hi)
        lam, vec = np.linalg.eigh(pr.P)
        self._L.value = np.sqrt(np.clip(lam, 0.0, None))[:, None] * vec.T
        self._q.value, self._A.value, self._b.value = pr.q, pr.A, pr.b
        if self._lo.size:
            self._lb.value = pr.lb[self._lo]
        if self._hi.size:
            self._ub.value = pr.ub[self._hi]
        return _run_cvxpy(self._prob, self._z, pr, self.solver, start)
