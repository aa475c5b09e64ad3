"""Tests of aiauv_gym.control.qp: persistent backends against the cvxpy oracle."""

from __future__ import annotations

import numpy as np
import pytest

from aiauv_gym.control.qp import (
    BACKENDS,
    CvxpyParamQP,
    DenseQP,
    QPProblem,
    make_problem,
    solve_with_cvxpy,
)
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError

M, N_CLF, N_BAR, U_MAX, DU_MAX = 15, 4, 18, 50.0, 10.0


def random_problem(rng: np.random.Generator) -> QPProblem:
    """Thesis-sized N-task QP over z = (u, delta), feasible by construction."""
    n = M + N_CLF
    A_mu = rng.normal(size=(14, M))
    P = np.zeros((n, n))
    P[:M, :M] = 2.0 * A_mu.T @ A_mu
    P[M:, M:] = np.diag(2.0 * 10.0 ** rng.uniform(0, 3, N_CLF))
    q = np.r_[2.0 * A_mu.T @ (5.0 * rng.normal(size=14)), np.zeros(N_CLF)]
    u_prev = rng.uniform(-45, 45, M)
    lo, hi = np.clip(u_prev - DU_MAX, -U_MAX, U_MAX), np.clip(u_prev + DU_MAX, -U_MAX, U_MAX)
    u0 = rng.uniform(lo, hi)
    clf = np.hstack([3.0 * rng.normal(size=(N_CLF, M)), -np.eye(N_CLF)])
    bar = rng.normal(size=(N_BAR, M))
    A = np.vstack([clf, np.hstack([-bar, np.zeros((N_BAR, N_CLF))])])
    b = np.r_[20.0 * rng.normal(size=N_CLF), -(bar @ u0 - rng.uniform(0, 3, N_BAR))]
    inf = np.full(N_CLF, np.inf)
    return QPProblem(P, q, A, b, np.r_[lo, -inf], np.r_[hi, inf])


@pytest.mark.parametrize("backend", BACKENDS)
def test_persistent_backend_matches_cvxpy(backend):
    rng = np.random.default_rng(1)
    qp = DenseQP(M + N_CLF, N_CLF + N_BAR, backend)
    for _ in range(60):
        pr = random_problem(rng)
        ref = solve_with_cvxpy(*pr)
        res = qp.solve(*pr)
        assert ref.solved and res.solved, (ref.status, res.status)
        assert abs(res.objective - ref.objective) <= 1e-5 * (1 + abs(ref.objective))
        assert pr.violation(res.z) <= 1e-6
        assert res.objective == pytest.approx(pr.objective(res.z))


def test_cvxpy_parameter_variant_matches_rebuild():
    rng = np.random.default_rng(2)
    param = CvxpyParamQP(M + N_CLF, N_CLF + N_BAR)
    for _ in range(10):
        pr = random_problem(rng)
        ref, res = solve_with_cvxpy(*pr), param.solve(*pr)
        assert res.solved and abs(res.objective - ref.objective) <= 1e-5 * (1 + abs(ref.objective))


def test_clarabel_solver_is_reused_between_solves():
    rng = np.random.default_rng(3)
    qp = DenseQP(M + N_CLF, N_CLF + N_BAR, "clarabel")
    qp.solve(*random_problem(rng))
    solver = qp._impl._solver
    assert solver is not None
    assert qp.solve(*random_problem(rng)).solved
    assert qp._impl._solver is solver


class _FailingModel:
    """Stand-in for daqp.Model that always reports infeasibility (exit flag -1)."""

    def setup(self, *args, **kwargs):
        return 1, 0.0

    def update(self, **kwargs):
        return 0

    def solve(self):
        return np.zeros(M + N_CLF), 0.0, -1, {"iterations": 3}


def test_daqp_failure_is_resolved_by_clarabel():
    rng = np.random.default_rng(4)
    qp = DenseQP(M + N_CLF, N_CLF + N_BAR, "daqp")
    qp._impl._model = _FailingModel()
    pr = random_problem(rng)
    res, ref = qp.solve(*pr), solve_with_cvxpy(*pr)
    assert res.backend == "daqp->clarabel"
    assert "infeasible" in res.detail
    assert res.solved and abs(res.objective - ref.objective) <= 1e-5 * (1 + abs(ref.objective))


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_problem_reports_status_without_nan(backend):
    # z0 <= -1 and -z0 <= -1 (z0 >= 1) cannot both hold.
    P, q = np.eye(2), np.zeros(2)
    A, b = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0])
    res = DenseQP(2, 2, backend).solve(P, q, A, b, [-5, -5], [5, 5])
    assert not res.solved
    assert res.z is None and res.objective == np.inf
    assert "Infeasible" in res.status
    assert solve_with_cvxpy(P, q, A, b).status == "infeasible"


def test_daqp_infeasibility_taken_without_clarabel_only_when_asked():
    # DAQP's false "infeasible" is still re-solved by default; with
    # confirm_infeasible=False the caller takes DAQP's word (no Clarabel solve)
    rng = np.random.default_rng(4)
    pr = random_problem(rng)
    trusting = DenseQP(M + N_CLF, N_CLF + N_BAR, "daqp", confirm_infeasible=False)
    trusting._impl._model = _FailingModel()
    res = trusting.solve(*pr)
    assert not res.solved and res.backend == "daqp" and res.status == "infeasible"
    P, q = np.eye(2), np.zeros(2)
    A, b = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0])
    for confirm, backend in ((True, "daqp->clarabel"), (False, "daqp")):
        res = DenseQP(2, 2, "daqp", confirm_infeasible=confirm).solve(P, q, A, b, [-5, -5], [5, 5])
        assert not res.solved and res.z is None and res.backend == backend


@pytest.mark.parametrize("backend", BACKENDS)
def test_box_only_problem(backend):
    res = DenseQP(3, 0, backend).solve(np.eye(3), [-10.0, 0.0, 10.0], np.zeros((0, 3)), [], -1, 1)
    assert res.solved
    np.testing.assert_allclose(res.z, [1.0, 0.0, -1.0], atol=1e-7)
    assert res.objective == pytest.approx(0.5 * 2.0 - 20.0, abs=1e-6)  # 1/2 z'Pz + q'z


def test_scaled_violation_measures_relative_excess():
    pr = make_problem(np.eye(2), np.zeros(2), [[1.0, 0.0]], [99.0], [-np.inf, 0.0], [np.inf, 1.0])
    assert pr.scaled_violation(np.array([99.0, 0.5])) == 0.0
    assert pr.scaled_violation(np.array([101.0, 0.5])) == pytest.approx(2.0 / 100.0)
    assert pr.scaled_violation(np.array([0.0, 3.0])) == pytest.approx(2.0 / 2.0)
    assert pr.violation(np.array([0.0, -0.5])) == pytest.approx(0.5)


def test_bad_inputs_raise_named_errors():
    P, q, A, b = np.eye(2), np.zeros(2), np.ones((1, 2)), np.ones(1)
    with pytest.raises(InputShapeError, match="A"):
        make_problem(P, q, np.ones((1, 3)), b)
    with pytest.raises(InputShapeError, match="P"):
        make_problem(np.eye(3), q, A, b)
    with pytest.raises(InputShapeError, match="lb"):
        make_problem(P, q, A, b, lb=np.zeros(3))
    with pytest.raises(NonFiniteError, match="q"):
        make_problem(P, [np.nan, 0.0], A, b)
    with pytest.raises(NonFiniteError, match="b"):
        make_problem(P, q, A, [np.inf])
    with pytest.raises(NonFiniteError, match="ub"):
        make_problem(P, q, A, b, ub=[np.nan, 1.0])
    with pytest.raises(ConfigurationError, match="lb must be <= ub"):
        make_problem(P, q, A, b, lb=[1.0, 0.0], ub=[0.0, 0.0])
    with pytest.raises(InputShapeError, match="DenseQP"):
        DenseQP(2, 2).solve(P, q, A, b)
    with pytest.raises(ConfigurationError, match="backend"):
        DenseQP(2, 1, backend="osqp")


@pytest.mark.parametrize("backend", BACKENDS)
def test_reset_makes_a_solve_independent_of_earlier_solves(backend):
    rng = np.random.default_rng(4)
    problems = [random_problem(rng) for _ in range(6)]
    used = DenseQP(M + N_CLF, N_CLF + N_BAR, backend)
    for pr in problems[:-1]:
        used.solve(*pr)  # builds up a warm start (DAQP's working set)
    used.reset()
    after_reset = used.solve(*problems[-1]).z
    fresh = DenseQP(M + N_CLF, N_CLF + N_BAR, backend).solve(*problems[-1]).z
    assert np.array_equal(after_reset, fresh)
