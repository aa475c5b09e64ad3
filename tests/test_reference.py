import numpy as np
import pytest

from aiauv_gym.control.reference import (
    PoseReference,
    ThirdOrderReference,
    quaternion_rate_matrix,
    quaternion_rate_pinv,
)
from aiauv_gym.errors import InputShapeError, NonFiniteError, ParameterError


def _quat_mul(a, b):
    a0, av = a[0], a[1:]
    b0, bv = b[0], b[1:]
    return np.r_[a0 * b0 - av @ bv, a0 * bv + b0 * av + np.cross(av, bv)]


def _conj(q):
    return np.r_[q[0], -q[1:]]


def _axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def test_scalar_step_is_monotone_and_matches_closed_form():
    omega = 0.5
    ref = ThirdOrderReference(1, damping=1.0, natural_frequency=omega)
    dt, n = 0.1, 400
    values = np.array([ref.step([1.0], dt).value[0] for _ in range(n)])
    t = dt * np.arange(1, n + 1)
    expected = 1 - np.exp(-omega * t) * (1 + omega * t + (omega * t) ** 2 / 2)
    np.testing.assert_allclose(values, expected, atol=1e-12)
    assert np.all(np.diff(values) >= 0.0)
    assert np.all(values <= 1.0)
    assert values[-1] == pytest.approx(1.0, abs=1e-6)


def test_default_gains_converge_without_overshoot():
    ref = ThirdOrderReference(3)
    np.testing.assert_allclose(ref.damping, 1.0)
    np.testing.assert_allclose(ref.natural_frequency, 0.12)
    target = np.array([2.0, -1.0, 0.5])
    values = np.array([ref.step(target, 0.5).value for _ in range(800)])
    np.testing.assert_allclose(values[-1], target, atol=1e-6)
    assert np.all(np.abs(values) <= np.abs(target) + 1e-12)


def _rk4_reference(ref, x0, sigma_r, dt, steps):
    A, B = ref.system_matrices
    x = x0.copy()
    for _ in range(steps):

        def f(x):
            return A @ x + B @ sigma_r

        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_exact_discretisation_matches_rk4():
    rng = np.random.default_rng(3)
    ref = ThirdOrderReference(4, damping=[0.5, 1.0, 1.5, 0.8], natural_frequency=[0.3, 1, 2, 0.7])
    ref.reset(rng.normal(size=4), rng.normal(size=4), rng.normal(size=4))
    x = np.concatenate(ref.state)
    for _ in range(3):
        sigma_r = rng.normal(size=4)
        out = ref.step(sigma_r, 0.8)
        x = _rk4_reference(ref, x, sigma_r, 1e-3, 800)
        np.testing.assert_allclose(np.concatenate(out), x, atol=1e-9)
        np.testing.assert_allclose(np.concatenate(ref.state), x, atol=1e-9)


def test_outputs_are_consistent_derivatives():
    rng = np.random.default_rng(5)
    ref = ThirdOrderReference(3, damping=[1.0, 0.7, 2.0], natural_frequency=[0.5, 1.0, 0.2])
    ref.reset(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    sigma_r = rng.normal(size=3)
    ref.step(sigma_r, 1.3)
    h = 1e-4
    s0, s1, s2 = (ref.state, ref.step(sigma_r, h), ref.step(sigma_r, h))
    np.testing.assert_allclose((s2.value - s0.value) / (2 * h), s1.velocity, atol=1e-7)
    np.testing.assert_allclose((s2.velocity - s0.velocity) / (2 * h), s1.acceleration, atol=1e-7)
    jerk = (s2.acceleration - s0.acceleration) / (2 * h)
    lam, w = ref.damping, ref.natural_frequency
    k = 2 * lam + 1
    ode = w**3 * (sigma_r - s1.value) - k * w**2 * s1.velocity - k * w * s1.acceleration
    np.testing.assert_allclose(jerk, ode, atol=1e-6)


def test_discretisation_cache_reuses_matrices():
    ref = ThirdOrderReference(2)
    ref.step([1.0, 1.0], 0.1)
    ref.step([1.0, 1.0], 0.1)
    ref.step([1.0, 1.0], 0.2)
    assert len(ref._cache) == 2


def test_quaternion_rate_matrix_properties():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w = rng.normal(size=3)
    T = quaternion_rate_matrix(q)
    np.testing.assert_allclose(T @ w, 0.5 * _quat_mul(q, np.r_[0.0, w]), atol=1e-15)
    np.testing.assert_allclose(quaternion_rate_pinv(q), np.linalg.pinv(T), atol=1e-12)
    np.testing.assert_allclose(quaternion_rate_pinv(2 * q), np.linalg.pinv(2 * T), atol=1e-12)


def _three_samples(ref, p_r, q_r, h):
    return ref.target, ref.step(p_r, q_r, h), ref.step(p_r, q_r, h)


@pytest.mark.parametrize("angle", [0.7, 2.8])
def test_pose_reference_angular_rates_match_finite_differences(angle):
    rng = np.random.default_rng(11)
    ref = PoseReference(damping=[1.0, 1.0, 1.0, 0.8, 0.9, 1.2, 1.5], natural_frequency=0.8)
    q0 = _axis_angle(rng.normal(size=3), 0.4)
    ref.reset(rng.normal(size=3), q0, rng.normal(size=3), rng.normal(size=3))
    p_r, q_r = rng.normal(size=3), _quat_mul(q0, _axis_angle([0.3, -1.0, 0.5], angle))
    ref.step(p_r, q_r, 1.1)
    h = 1e-4
    a, b, c = _three_samples(ref, p_r, q_r, h)
    for target in (a, b, c):
        assert np.linalg.norm(target.quaternion) == pytest.approx(1.0, abs=1e-14)
    # Body-frame rate: q(t + h) = q(t) (x) exp(omega h / 2).
    omega_fd = 2 * _quat_mul(_conj(b.quaternion), (c.quaternion - a.quaternion) / (2 * h))
    assert omega_fd[0] == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(omega_fd[1:], b.angular_velocity, atol=1e-7)
    forward = _quat_mul(_conj(b.quaternion), c.quaternion)
    np.testing.assert_allclose(2 * forward[1:] / h, b.angular_velocity, atol=1e-3)
    omega_dot_fd = (c.angular_velocity - a.angular_velocity) / (2 * h)
    np.testing.assert_allclose(omega_dot_fd, b.angular_acceleration, atol=1e-6)
    np.testing.assert_allclose((c.position - a.position) / (2 * h), b.velocity, atol=1e-7)
    np.testing.assert_allclose((c.velocity - a.velocity) / (2 * h), b.acceleration, atol=1e-7)
    assert np.linalg.norm(b.angular_velocity) > 0.05


def test_pose_reset_velocities_are_reproduced():
    w = np.array([0.1, -0.3, 0.2])
    v = np.array([0.5, 0.0, -0.1])
    ref = PoseReference()
    target = ref.reset([1.0, 2.0, 3.0], _axis_angle([1, 1, 0], 1.0), v, w)
    np.testing.assert_allclose(target.angular_velocity, w, atol=1e-14)
    np.testing.assert_allclose(target.angular_acceleration, 0.0, atol=1e-14)
    np.testing.assert_allclose(target.velocity, v)
    np.testing.assert_allclose(target.acceleration, 0.0)


def test_pose_reference_converges_to_set_point():
    ref = PoseReference(natural_frequency=0.5)
    q_r = _axis_angle([0, 0, 1], 1.5)
    p_r = np.array([1.0, -2.0, 0.5])
    for _ in range(200):
        target = ref.step(p_r, q_r, 0.5)
    np.testing.assert_allclose(target.position, p_r, atol=1e-6)
    np.testing.assert_allclose(target.quaternion, q_r, atol=1e-6)
    np.testing.assert_allclose(target.angular_velocity, 0.0, atol=1e-6)


def test_hemisphere_flip():
    ref = PoseReference(natural_frequency=0.5)
    q_r = _axis_angle([1, 0, 0], 0.6)
    norms = []
    for _ in range(200):
        target = ref.step(np.zeros(3), -q_r, 0.5)
        norms.append(np.linalg.norm(ref.state.value[3:]))
    np.testing.assert_allclose(ref.quaternion_target, q_r)
    np.testing.assert_allclose(target.quaternion, q_r, atol=1e-6)  # short way, same sign
    assert min(norms) > 0.9


def test_antipodal_target_is_the_same_attitude():
    q0 = _axis_angle([0, 1, 1], 2.0)
    ref = PoseReference(natural_frequency=1.0)
    ref.reset(np.zeros(3), q0)
    for _ in range(20):
        target = ref.step(np.zeros(3), -q0, 0.3)
    np.testing.assert_allclose(target.quaternion, q0, atol=1e-14)
    np.testing.assert_allclose(target.angular_velocity, 0.0, atol=1e-14)


def test_flip_is_kept_while_target_is_unchanged():
    ref = PoseReference(natural_frequency=1.0)
    q_r = _axis_angle([0, 0, 1], 3.0)  # scalar part ~0.07
    ref.step(np.zeros(3), q_r, 0.1)
    used = ref.quaternion_target.copy()
    for _ in range(50):
        ref.step(np.zeros(3), q_r, 0.1)
    np.testing.assert_array_equal(ref.quaternion_target, used)
    ref.reset(np.zeros(3), [1.0, 0.0, 0.0, 0.0])
    assert ref.quaternion_target is None


def test_bad_inputs_raise():
    with pytest.raises(ParameterError):
        ThirdOrderReference(0)
    with pytest.raises(ParameterError):
        ThirdOrderReference(2, damping=-1.0)
    with pytest.raises(ParameterError):
        ThirdOrderReference(2, natural_frequency=[0.1, 0.0])
    with pytest.raises(InputShapeError):
        ThirdOrderReference(2, natural_frequency=[0.1, 0.2, 0.3])
    ref = ThirdOrderReference(2)
    with pytest.raises(InputShapeError):
        ref.step([1.0, 2.0, 3.0], 0.1)
    with pytest.raises(NonFiniteError):
        ref.step([1.0, np.nan], 0.1)
    for dt in (0.0, -0.1, np.inf):
        with pytest.raises(ParameterError):
            ref.step([1.0, 2.0], dt)
    with pytest.raises(InputShapeError):
        ref.reset([1.0])
    with pytest.raises(InputShapeError):
        ref.reset([1.0, 2.0], velocity=[1.0])
    pose = PoseReference()
    with pytest.raises(InputShapeError):
        PoseReference(damping=[1.0, 1.0, 1.0])
    with pytest.raises(ParameterError):
        pose.step(np.zeros(3), np.zeros(4), 0.1)
    with pytest.raises(InputShapeError):
        pose.step(np.zeros(3), np.ones(3), 0.1)
    with pytest.raises(InputShapeError):
        pose.step(np.zeros(2), np.r_[1.0, 0, 0, 0], 0.1)
    with pytest.raises(ParameterError):
        pose.reset(np.zeros(3), np.zeros(4))
    with pytest.raises(NonFiniteError):
        pose.reset(np.zeros(3), [np.nan, 0, 0, 0])
