"""Kinematics of the AIAUV: forward kinematics, Jacobians and their derivatives.

Every Jacobian is checked against central finite differences of the forward
kinematics, on seeded random configurations, for both reference vehicles.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aiauv_gym.errors import InputShapeError, NonFiniteError
from aiauv_gym.model import AIAUV

FD_STEP = 1e-6
FD_TOL = 1e-7


def _vee(twist_hat: np.ndarray) -> np.ndarray:
    """(v, omega) of a 4x4 element of se(3)."""
    w = twist_hat[:3, :3]
    return np.array([*twist_hat[:3, 3], w[2, 1], w[0, 2], w[1, 0]])


def _xi_rate(model: AIAUV, xi: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    return model.kinematic_jacobian(xi[3:7]) @ zeta


def _advance(model: AIAUV, xi: np.ndarray, zeta: np.ndarray, h: float) -> np.ndarray:
    """One RK4 step of xi_dot = J_xi(q) zeta with zeta constant; quaternion renormalised."""
    k1 = _xi_rate(model, xi, zeta)
    k2 = _xi_rate(model, xi + 0.5 * h * k1, zeta)
    k3 = _xi_rate(model, xi + 0.5 * h * k2, zeta)
    k4 = _xi_rate(model, xi + h * k3, zeta)
    out = xi + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out[3:7] /= np.linalg.norm(out[3:7])
    return out


def _trajectory(model, rng, random_state, n_points=3, dt=0.1):
    """Configurations along xi_dot = J_xi(q) zeta from a random state, with that zeta."""
    x = random_state(model, rng, speed=0.8)
    xi, zeta = x[: model.n_config], x[model.n_config :]
    points = []
    for _ in range(n_points):
        points.append(xi.copy())
        for _ in range(10):
            xi = _advance(model, xi, zeta, dt / 10)
    return points, zeta


def _body_twists_fd(model, pose_fn, xi, zeta):
    """Body twists vee(H^-1 dH/dt) from central differences of pose_fn along the flow."""
    h_plus = pose_fn(_advance(model, xi, zeta, FD_STEP))
    h_minus = pose_fn(_advance(model, xi, zeta, -FD_STEP))
    h_0 = pose_fn(xi)
    dh = (h_plus - h_minus) / (2 * FD_STEP)
    return np.linalg.solve(h_0, dh)


# --------------------------------------------------------------- forward kinematics
def test_straight_vehicle_lies_along_base_x(model):
    xi = model.initial_state(p=(1.0, -2.0, -10.0))[: model.n_config]
    poses = model.link_poses(xi)
    lengths = model.params.link_lengths
    origins = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    np.testing.assert_allclose(
        poses[:, :3, 3], np.c_[1.0 + origins, np.full((model.n_links, 2), [-2.0, -10.0])]
    )
    np.testing.assert_allclose(poses[:, :3, :3], np.broadcast_to(np.eye(3), (model.n_links, 3, 3)))
    ee = model.end_effector_pose(xi)
    np.testing.assert_allclose(ee[:3, 3], [1.0 + lengths.sum(), -2.0, -10.0])


def test_first_joint_turns_the_rest_of_the_chain(model):
    """Joint 1 rotates about z: at +90 deg, every link beyond it points along world +y."""
    theta = np.zeros(model.n_joints)
    theta[0] = np.pi / 2
    poses = model.link_poses(model.initial_state(theta=theta)[: model.n_config])
    l0 = model.params.link_lengths[0]
    np.testing.assert_allclose(poses[1, :3, 3], [l0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        poses[1:, :3, 0], np.tile([0.0, 1.0, 0.0], (model.n_links - 1, 1)), atol=1e-15
    )


def test_link_poses_are_rigid_transforms(model, rng, random_state):
    xi = random_state(model, rng)[: model.n_config]
    poses = model.link_poses(xi)
    for h in poses:
        np.testing.assert_allclose(h[:3, :3].T @ h[:3, :3], np.eye(3), atol=1e-13)
        assert np.linalg.det(h[:3, :3]) == pytest.approx(1.0, abs=1e-13)
        np.testing.assert_array_equal(h[3], [0.0, 0.0, 0.0, 1.0])
    # consecutive origins are one link length apart along the proximal link's x axis
    for i in range(model.n_joints):
        step = poses[i + 1, :3, 3] - poses[i, :3, 3]
        np.testing.assert_allclose(step, model.params.link_lengths[i] * poses[i, :3, 0], atol=1e-13)


def test_rotation_and_quaternion_rate_match_independent_formulas(model, rng):
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        jxi = model.kinematic_jacobian(q)
        expected_r = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()  # scalar last
        np.testing.assert_allclose(jxi[:3, :3], expected_r, atol=1e-14)
        omega = rng.normal(size=3)
        # q_dot = 0.5 q (x) (0, omega), Hamilton product, body-frame omega
        eta, eps = q[0], q[1:]
        expected_qdot = 0.5 * np.r_[-eps @ omega, eta * omega + np.cross(eps, omega)]
        np.testing.assert_allclose(jxi[3:7, 3:6] @ omega, expected_qdot, atol=1e-14)
        np.testing.assert_array_equal(jxi[7:, 6:], np.eye(model.n_joints))
        assert not np.any(jxi[:3, 3:]) and not np.any(jxi[3:7, :3]) and not np.any(jxi[7:, :6])


# --------------------------------------------------------------------- Jacobians
def test_link_jacobians_match_finite_differences_of_link_poses(model, rng, random_state):
    points, zeta = _trajectory(model, rng, random_state)
    for xi in points:
        jac = model.link_jacobians(xi[7:])
        x_hat = _body_twists_fd(model, model.link_poses, xi, zeta)
        for i in range(model.n_links):
            np.testing.assert_allclose(x_hat[i, 3], 0.0, atol=FD_TOL)
            np.testing.assert_allclose(x_hat[i, :3, :3], -x_hat[i, :3, :3].T, atol=FD_TOL)
            np.testing.assert_allclose(
                _vee(x_hat[i]), jac[i] @ zeta, atol=FD_TOL, rtol=0, err_msg=f"link {i}"
            )


def test_link_jacobians_have_the_chain_structure(model, rng, random_state):
    jac = model.link_jacobians(random_state(model, rng)[7 : model.n_config])
    np.testing.assert_array_equal(jac[0], np.eye(6, model.n_dof))
    axes = model.params.joint_axes
    for i in range(1, model.n_links):
        assert not np.any(jac[i][:, 6 + i :]), "distal joints must not move link i"
        np.testing.assert_array_equal(jac[i][:, 5 + i], np.r_[0.0, 0.0, 0.0, axes[i - 1]])


def test_end_effector_jacobian_matches_finite_differences(model, rng, random_state):
    points, zeta = _trajectory(model, rng, random_state)
    for xi in points:
        x_hat = _body_twists_fd(model, model.end_effector_pose, xi, zeta)
        np.testing.assert_allclose(
            _vee(x_hat), model.end_effector_jacobian(xi[7:]) @ zeta, atol=FD_TOL, rtol=0
        )


def _jacobian_along(model, fn, theta, theta_dot):
    return (fn(theta + FD_STEP * theta_dot) - fn(theta - FD_STEP * theta_dot)) / (2 * FD_STEP)


def test_link_jacobian_derivatives_match_finite_differences(model, rng, random_state):
    for _ in range(3):
        theta = random_state(model, rng)[7 : model.n_config]
        theta_dot = rng.uniform(-1.0, 1.0, model.n_joints)
        expected = _jacobian_along(model, model.link_jacobians, theta, theta_dot)
        np.testing.assert_allclose(
            model.link_jacobian_derivatives(theta, theta_dot), expected, atol=FD_TOL, rtol=0
        )


def test_end_effector_jacobian_derivative_matches_finite_differences(model, rng, random_state):
    for _ in range(3):
        theta = random_state(model, rng)[7 : model.n_config]
        theta_dot = rng.uniform(-1.0, 1.0, model.n_joints)
        expected = _jacobian_along(model, model.end_effector_jacobian, theta, theta_dot)
        np.testing.assert_allclose(
            model.end_effector_jacobian_derivative(theta, theta_dot), expected, atol=FD_TOL, rtol=0
        )


def test_link_twists_equal_jacobian_products(model, rng, random_state):
    x = random_state(model, rng, speed=1.0)
    theta, zeta = x[7 : model.n_config], x[model.n_config :]
    twist, acc = model.link_twists(theta, zeta)
    jac = model.link_jacobians(theta)
    djac = model.link_jacobian_derivatives(theta, zeta[6:])
    np.testing.assert_allclose(twist, np.einsum("irc,c->ir", jac, zeta), atol=1e-13)
    np.testing.assert_allclose(acc, np.einsum("irc,c->ir", djac, zeta), atol=1e-13)


# ------------------------------------------------------------------- bad input
def test_kinematics_reject_bad_input(model):
    xi = model.initial_state()[: model.n_config]
    with pytest.raises(InputShapeError):
        model.link_poses(xi[:-1])
    with pytest.raises(InputShapeError):
        model.link_jacobians(np.zeros(model.n_joints + 1))
    with pytest.raises(InputShapeError):
        model.link_jacobian_derivatives(np.zeros(model.n_joints), np.zeros(2 * model.n_joints))
    for bad in (np.nan, np.inf, -np.inf):
        theta = np.zeros(model.n_joints)
        theta[-1] = bad
        with pytest.raises(NonFiniteError):
            model.link_jacobians(theta)
        with pytest.raises(NonFiniteError):
            model.end_effector_jacobian_derivative(np.zeros(model.n_joints), theta)
        bad_xi = xi.copy()
        bad_xi[0] = bad
        with pytest.raises(NonFiniteError):
            model.end_effector_pose(bad_xi)
    zero_q = xi.copy()
    zero_q[3:7] = 0.0
    with pytest.raises(NonFiniteError):
        model.link_poses(zero_q)
    with pytest.raises(NonFiniteError):
        model.kinematic_jacobian(np.zeros(4))
    with pytest.raises(InputShapeError):
        model.kinematic_jacobian(np.ones(3))
