import numpy as np
import pytest

from aiauv_gym.errors import InputShapeError, NonFiniteError
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model import actuation as act

LIMIT = np.deg2rad(60.0)
THETA0 = np.array([np.pi / 6, 0.0] * 4)


def _unit_rows(rng, k):
    v = rng.normal(size=(k, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _skewed_params():
    """Eelume chain with random joint axes and off-axis, oblique thrusters (general geometry)."""
    rng = np.random.default_rng(42)
    return VehicleParams.eelume(
        joint_axes=_unit_rows(rng, 8),
        thruster_directions=_unit_rows(rng, 7),
        thruster_positions=rng.uniform(-0.1, 0.4, size=(7, 3)),
    )


MODELS = {
    "eelume": AIAUV(),
    "three_link": AIAUV(VehicleParams.three_link()),
    "chain5": AIAUV(VehicleParams.chain(5)),
    "skewed": AIAUV(_skewed_params()),
}
# Vehicles whose B(theta) has full row rank at generic theta (sigma > 0); three_link and
# chain(5) have too few independent thrusters, sigma == 0 identically.
FULL_RANK = {
    "eelume": MODELS["eelume"],
    "chain8": AIAUV(VehicleParams.chain(8)),
    "skewed": MODELS["skewed"],
}


def _thetas(model, seed, count=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-LIMIT, LIMIT, size=(count, model.n_joints))


def _sigma_numpy(model, theta):
    b = model.actuator_matrix(theta)
    return np.linalg.det(b @ b.T)


def _hadamard_ratio(model, theta):
    b = model.actuator_matrix(theta)
    g = b @ b.T
    return np.linalg.det(g) / np.prod(np.diag(g))


# ------------------------------------------------------------------ B and its derivatives
@pytest.mark.parametrize("name", list(MODELS))
def test_geometric_columns_match_model(name):
    model = MODELS[name]
    for theta in _thetas(model, 0):
        b, _, _ = act.actuator_matrix_derivatives(model, theta)
        np.testing.assert_allclose(b, model.actuator_matrix(theta), rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", list(MODELS))
def test_first_derivative_vs_finite_differences(name):
    model = MODELS[name]
    h = 1e-6
    for theta in _thetas(model, 1):
        _, db, _ = act.actuator_matrix_derivatives(model, theta)
        for j, e in enumerate(np.eye(model.n_joints)):
            fd = (model.actuator_matrix(theta + h * e) - model.actuator_matrix(theta - h * e)) / (
                2 * h
            )
            np.testing.assert_allclose(db[j], fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", list(MODELS))
def test_second_derivative_vs_finite_differences(name):
    model = MODELS[name]
    h = 1e-4
    eye = np.eye(model.n_joints)
    theta = _thetas(model, 2, count=1)[0]
    _, _, ddb = act.actuator_matrix_derivatives(model, theta)
    bm = model.actuator_matrix
    for j in range(model.n_joints):
        for l in range(model.n_joints):
            ej, el = h * eye[j], h * eye[l]
            fd = (
                bm(theta + ej + el)
                - bm(theta + ej - el)
                - bm(theta - ej + el)
                + bm(theta - ej - el)
            ) / (4 * h * h)
            np.testing.assert_allclose(ddb[j, l], fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", list(MODELS))
def test_second_derivative_symmetric_and_joint_columns_constant(name):
    model = MODELS[name]
    p, n = model.n_thrusters, model.n_joints
    theta = _thetas(model, 3, count=1)[0]
    b, db, ddb = act.actuator_matrix_derivatives(model, theta)
    assert b.shape == (6 + n, p + n)
    assert db.shape == (n, 6 + n, p + n)
    assert ddb.shape == (n, n, 6 + n, p + n)
    np.testing.assert_array_equal(ddb, ddb.transpose(1, 0, 2, 3))
    assert np.abs(ddb).max() > 0.1  # not trivially symmetric
    np.testing.assert_array_equal(db[:, :, p:], 0.0)
    np.testing.assert_array_equal(ddb[:, :, :, p:], 0.0)


# ---------------------------------------------------------------------- the index
@pytest.mark.parametrize("name", list(FULL_RANK))
def test_value_matches_numpy_det(name):
    model = FULL_RANK[name]
    for theta in _thetas(model, 4):
        value = act.actuation_index(model, theta).value
        assert value > 0.0
        assert value == pytest.approx(_sigma_numpy(model, theta), rel=1e-9)


@pytest.mark.parametrize("name", list(FULL_RANK))
def test_gradient_vs_finite_differences(name):
    model = FULL_RANK[name]
    h = 1e-6
    for theta in _thetas(model, 5):
        res = act.actuation_index(model, theta)
        assert res.gradient.shape == (model.n_joints,)
        fd = np.array(
            [
                (_sigma_numpy(model, theta + h * e) - _sigma_numpy(model, theta - h * e)) / (2 * h)
                for e in np.eye(model.n_joints)
            ]
        )
        scale = max(np.abs(fd).max(), res.value)
        np.testing.assert_allclose(res.gradient, fd, rtol=0, atol=1e-7 * scale)


@pytest.mark.parametrize("name", list(FULL_RANK))
def test_analytic_hessian_vs_finite_differences(name):
    model = FULL_RANK[name]
    h = 1e-6
    for theta in _thetas(model, 6):
        assert _hadamard_ratio(model, theta) > 1e3 * act.SINGULAR_RTOL  # analytic path taken
        res = act.actuation_index(model, theta)
        assert res.hessian.shape == (model.n_joints, model.n_joints)
        fd = np.array(
            [
                (
                    act.actuation_index(model, theta + h * e).gradient
                    - act.actuation_index(model, theta - h * e).gradient
                )
                / (2 * h)
                for e in np.eye(model.n_joints)
            ]
        )
        scale = np.abs(fd).max()
        np.testing.assert_allclose(res.hessian, 0.5 * (fd + fd.T), rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(res.hessian, res.hessian.T, rtol=0, atol=1e-12 * scale)


def test_hessian_vs_second_differences_of_sigma():
    model = MODELS["eelume"]
    theta = _thetas(model, 7, count=1)[0]
    hess = act.actuation_index(model, theta).hessian
    h, eye = 1e-3, np.eye(model.n_joints)
    s = lambda t: _sigma_numpy(model, t)  # noqa: E731
    for j in range(model.n_joints):
        for l in range(model.n_joints):
            ej, el = h * eye[j], h * eye[l]
            fd = (
                s(theta + ej + el) - s(theta + ej - el) - s(theta - ej + el) + s(theta - ej - el)
            ) / (4 * h * h)
            assert hess[j, l] == pytest.approx(fd, abs=1e-5 * np.abs(hess).max())


@pytest.mark.parametrize("name", list(FULL_RANK))
def test_singular_path_agrees_with_analytic_path(name):
    model = FULL_RANK[name]
    theta = _thetas(model, 8, count=1)[0]
    sigma, grad, hess = act.actuation_index_kernel(model._pk, theta)
    bt, dbt, _ = act.thruster_columns(model._pk, theta, False)
    s2, g2, h2 = act._singular_index(model._pk, theta, bt, dbt)
    assert s2 == pytest.approx(sigma, rel=1e-9)
    np.testing.assert_allclose(g2, grad, rtol=0, atol=1e-10 * np.abs(grad).max())
    np.testing.assert_allclose(h2, hess, rtol=0, atol=1e-7 * np.abs(hess).max())


def test_singular_at_zero_is_finite_and_correct():
    model = MODELS["eelume"]
    n = model.n_joints
    res = act.actuation_index(model, np.zeros(n))
    assert abs(res.value) <= 1e-12
    assert np.all(np.isfinite(res.gradient)) and np.all(np.isfinite(res.hessian))
    np.testing.assert_allclose(res.gradient, 0.0, atol=1e-12)  # sigma >= 0 has its minimum here
    np.testing.assert_allclose(res.hessian, res.hessian.T, atol=1e-12)
    h, eye = 1e-3, np.eye(n)
    s = lambda t: _sigma_numpy(model, t)  # noqa: E731
    fd = np.array(
        [
            [
                (
                    s(h * (eye[j] + eye[l]))
                    - s(h * (eye[j] - eye[l]))
                    - s(h * (eye[l] - eye[j]))
                    + s(-h * (eye[j] + eye[l]))
                )
                / (4 * h * h)
                for l in range(n)
            ]
            for j in range(n)
        ]
    )
    assert np.abs(res.hessian).max() > 0.1
    np.testing.assert_allclose(res.hessian, fd, rtol=0, atol=1e-5)


@pytest.mark.parametrize("name", ["three_link", "chain5"])
def test_rank_deficient_vehicles_give_zero_and_finite(name):
    model = MODELS[name]
    for theta in _thetas(model, 9):
        res = act.actuation_index(model, theta)
        assert abs(res.value) <= 1e-12
        assert np.all(np.isfinite(res.gradient)) and np.all(np.isfinite(res.hessian))


def test_thesis_initial_configuration():
    res = act.actuation_index(MODELS["eelume"], THETA0)
    assert res.value == pytest.approx(0.2095, abs=1e-3)


@pytest.mark.parametrize("name", list(MODELS))
def test_directional_kernel_is_the_hessian_along_v(name):
    """(sigma, grad, v^T H v) of the directional kernel against the full kernel, on both
    paths: generic angles (analytic for the full-rank vehicles) and theta = 0, where the
    default vehicle is singular and both kernels take the adjugate path."""
    model = MODELS[name]
    rng = np.random.default_rng(13)
    thetas = [*_thetas(model, 11, count=4), np.zeros(model.n_joints)]
    for theta in thetas:
        sigma, grad, hess = act.actuation_index_kernel(model._pk, theta)
        scale = max(np.abs(hess).max(), 1e-12)
        for v in (rng.normal(size=model.n_joints), np.zeros(model.n_joints)):
            s2, g2, q = act.actuation_index_directional_kernel(model._pk, theta, v)
            assert s2 == pytest.approx(sigma, rel=1e-12, abs=1e-15)
            np.testing.assert_allclose(g2, grad, rtol=0, atol=1e-12 * max(np.abs(grad).max(), 1))
            # (floor: the FD noise of the singular path, ~1e-9 where sigma == 0 identically)
            assert q == pytest.approx(v @ hess @ v, abs=(1e-6 * scale + 1e-8) * (1 + v @ v))


@pytest.mark.parametrize("name", list(MODELS))
def test_directional_columns_are_the_full_tensor_contracted_bit_for_bit(name):
    """directional_columns skips the full ddBt: same Bt, dBt and ddBt[v, v] to the bit."""
    model = MODELS[name]
    rng = np.random.default_rng(17)
    for theta in [*_thetas(model, 12, count=4), np.zeros(model.n_joints)]:
        bt, dbt, ddbt = act.thruster_columns(model._pk, theta, True)
        for v in (rng.normal(size=model.n_joints), np.zeros(model.n_joints)):
            bt2, dbt2, ddbv = act.directional_columns(model._pk, theta, v)
            assert np.array_equal(bt2, bt) and np.array_equal(dbt2, dbt)
            assert np.array_equal(ddbv, act._along(dbt, ddbt, v)[1])
            assert np.array_equal(act._along_first(dbt, v), act._along(dbt, ddbt, v)[0])


def test_kernel_matches_wrapper():
    model = MODELS["eelume"]
    theta = _thetas(model, 10, count=1)[0]
    sigma, grad, hess = act.actuation_index_kernel(model._pk, theta)
    res = act.actuation_index(model, theta)
    assert isinstance(res, act.ActuationIndex)
    assert res.value == sigma
    np.testing.assert_array_equal(res.gradient, grad)
    np.testing.assert_array_equal(res.hessian, hess)


@pytest.mark.parametrize("func", [act.actuation_index, act.actuator_matrix_derivatives])
def test_bad_input_raises(func):
    model = MODELS["eelume"]
    with pytest.raises(InputShapeError):
        func(model, np.zeros(7))
    with pytest.raises(InputShapeError):
        func(model, np.zeros((2, 8)))
    bad = np.zeros(8)
    bad[3] = np.nan
    with pytest.raises(NonFiniteError):
        func(model, bad)
    bad[3] = np.inf
    with pytest.raises(NonFiniteError):
        func(model, bad)
