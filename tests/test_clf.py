import numpy as np
import pytest

from aiauv_gym.control.clf import RESCLF
from aiauv_gym.errors import InputShapeError, NonFiniteError, ParameterError

CASES = [(3, 2, 0.5), (4, 1, 0.3), (1, 2, 0.9), (2, 1, 1.0)]


@pytest.mark.parametrize(("dim", "degree", "eps"), CASES)
def test_care_residual_and_positive_definite(dim, degree, eps):
    clf = RESCLF(dim, degree, eps)
    F, G, P, Q = clf.F, clf.G, clf.P, clf.Q
    residual = F.T @ P + P @ F - P @ G @ G.T @ P + Q
    np.testing.assert_allclose(residual, 0.0, atol=1e-10)
    for M in (P, clf.P_eps):
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0.0
    assert clf.gamma == pytest.approx(1.0 / np.linalg.eigvalsh(P).max())


def test_p_eps_scaling_matches_thesis():
    eps = 0.4
    clf2 = RESCLF(3, 2, eps)
    M = np.diag(np.r_[np.full(3, 1 / eps), np.ones(3)])
    np.testing.assert_allclose(clf2.P_eps, M @ clf2.P @ M)
    clf1 = RESCLF(3, 1, eps)
    np.testing.assert_allclose(clf1.P_eps, clf1.P / eps**2)
    np.testing.assert_allclose(clf1.P, np.eye(3), atol=1e-12)  # -P^2 + I = 0


def test_custom_q():
    rng = np.random.default_rng(0)
    L = rng.normal(size=(4, 4))
    Q = L @ L.T + 0.5 * np.eye(4)
    clf = RESCLF(2, 2, 0.5, Q=Q)
    P = clf.P
    residual = clf.F.T @ P + P @ clf.F - P @ clf.G @ clf.G.T @ P + Q
    np.testing.assert_allclose(residual, 0.0, atol=1e-9)
    assert clf.gamma == pytest.approx(np.linalg.eigvalsh(Q).min() / np.linalg.eigvalsh(P).max())


@pytest.mark.parametrize(("dim", "degree", "eps"), CASES)
def test_lie_derivatives_match_finite_differences(dim, degree, eps):
    rng = np.random.default_rng(42 + dim + degree)
    clf = RESCLF(dim, degree, eps)
    F, G = clf.F, clf.G
    m = dim + 2
    for _ in range(5):
        eta = rng.normal(size=degree * dim)
        A = rng.normal(size=(dim, m))
        b = rng.normal(size=dim)
        u = rng.normal(size=m)
        eta_dot = F @ eta + G @ (b + A @ u)
        h = 1e-6
        fd = (clf.value(eta + h * eta_dot) - clf.value(eta - h * eta_dot)) / (2 * h)
        lf, lg = clf.lie_derivatives(eta, A, b)
        assert isinstance(lf, float)
        assert lg.shape == (m,)
        assert lf + lg @ u == pytest.approx(fd, rel=1e-7, abs=1e-7)
        a, rhs = clf.constraint(eta, A, b)
        np.testing.assert_allclose(a, lg)
        assert rhs == pytest.approx(-clf.gamma / eps * clf.value(eta) - lf)


def _equality_input(clf, eta, A, b):
    a, rhs = clf.constraint(eta, A, b)
    norm2 = a @ a
    return np.zeros_like(a) if norm2 < 1e-300 else a * rhs / norm2


def _pointwise_min_norm_input(clf, eta, A, b):
    a, rhs = clf.constraint(eta, A, b)
    if rhs >= 0.0:
        return np.zeros_like(a)
    return a * rhs / (a @ a)


def _simulate(clf, controller, eta0, t_end, dt):
    dim = clf.dim
    A, b = np.eye(dim), np.zeros(dim)

    def f(eta):
        return clf.F @ eta + clf.G @ (b + A @ controller(clf, eta, A, b))

    eta, values = eta0.copy(), [clf.value(eta0)]
    for _ in range(int(round(t_end / dt))):
        k1 = f(eta)
        k2 = f(eta + 0.5 * dt * k1)
        k3 = f(eta + 0.5 * dt * k2)
        k4 = f(eta + dt * k3)
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        values.append(clf.value(eta))
    return np.arange(len(values)) * dt, np.array(values)


@pytest.mark.parametrize("degree", [1, 2])
@pytest.mark.parametrize("controller", [_equality_input, _pointwise_min_norm_input])
def test_closed_loop_decay_rate(degree, controller):
    clf = RESCLF(3, degree, 0.5)
    eta0 = np.random.default_rng(7).normal(size=3 * degree)
    t, V = _simulate(clf, controller, eta0, t_end=3.0, dt=1e-3)
    bound = V[0] * np.exp(-clf.gamma / clf.epsilon * t)
    assert np.all(V <= bound * (1 + 1e-6) + 1e-12)
    assert bound[-1] < 0.2 * V[0]  # the bound is not trivial over the horizon


def test_equality_input_gives_exact_rate():
    clf = RESCLF(2, 2, 0.6)
    eta0 = np.array([1.0, -0.5, 0.3, 0.2])
    t, V = _simulate(clf, _equality_input, eta0, t_end=2.0, dt=1e-3)
    np.testing.assert_allclose(V, V[0] * np.exp(-clf.rate * t), rtol=1e-6)


@pytest.mark.parametrize(
    ("args", "kwargs"),
    [
        ((0, 2, 0.5), {}),
        ((3, 3, 0.5), {}),
        ((3, 2, 0.0), {}),
        ((3, 2, -1.0), {}),
        ((3, 2, np.nan), {}),
        ((2, 2, 0.5), {"Q": -np.eye(4)}),
        ((2, 2, 0.5), {"Q": np.triu(np.ones((4, 4)))}),
    ],
)
def test_bad_parameters_raise(args, kwargs):
    with pytest.raises(ParameterError):
        RESCLF(*args, **kwargs)


def test_bad_shapes_raise():
    with pytest.raises(InputShapeError):
        RESCLF(2, 2, 0.5, Q=np.eye(2))
    clf = RESCLF(3, 2, 0.5)
    eta, A, b = np.zeros(6), np.zeros((3, 5)), np.zeros(3)
    with pytest.raises(InputShapeError):
        clf.value(np.zeros(3))
    with pytest.raises(InputShapeError):
        clf.lie_derivatives(np.zeros(5), A, b)
    with pytest.raises(InputShapeError):
        clf.lie_derivatives(eta, np.zeros((4, 5)), b)
    with pytest.raises(InputShapeError):
        clf.lie_derivatives(eta, np.zeros(3), b)
    with pytest.raises(InputShapeError):
        clf.constraint(eta, A, np.zeros(4))
    with pytest.raises(NonFiniteError):
        clf.constraint(eta, np.full((3, 5), np.inf), b)
    with pytest.raises(NonFiniteError):
        clf.value(np.full(6, np.nan))


def test_row_terms_equal_the_checked_constraint_and_value():
    rng = np.random.default_rng(42)
    for degree in (1, 2):
        clf = RESCLF(3, degree, 0.7)
        eta, A, b = rng.normal(size=3 * degree), rng.normal(size=(3, 5)), rng.normal(size=3)
        a, rhs, v = clf.row_terms(eta, A, b)
        row = clf.constraint(eta, A, b)
        np.testing.assert_allclose(a, row.a, rtol=1e-12)
        assert rhs == pytest.approx(row.rhs, rel=1e-12)
        assert v == pytest.approx(clf.value(eta), rel=1e-12)
