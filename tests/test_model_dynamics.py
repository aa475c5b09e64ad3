"""Dynamics of the AIAUV as physical properties, on both reference vehicles.

Mass matrix, Coriolis skew symmetry, energy and momentum conservation, restoring
forces, the actuator matrix, the control-affine split, the integrators and the
validation of states and inputs.
"""

from __future__ import annotations

import numpy as np
import pytest

from aiauv_gym.errors import AIAUVError, ConfigurationError, InputShapeError, NonFiniteError
from aiauv_gym.model import AIAUV

FD_STEP = 1e-6


def _zeta(model: AIAUV, x: np.ndarray) -> np.ndarray:
    return x[model.n_config :]


def _theta(model: AIAUV, x: np.ndarray) -> np.ndarray:
    return x[7 : model.n_config]


def _zeta_dot(model: AIAUV, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    return model.dynamics(x, u)[model.n_config :]


# ------------------------------------------------------------------ mass matrix
def test_mass_matrix_is_symmetric_positive_definite(model, rng, random_state):
    for _ in range(5):
        m = model.mass_matrix(_theta(model, random_state(model, rng)))
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 1e-3


def test_mass_matrix_equals_sum_over_links(model, rng, random_state):
    theta = _theta(model, random_state(model, rng))
    jac = model.link_jacobians(theta)
    expected = sum(j.T @ mi @ j for j, mi in zip(jac, model.params.link_mass_matrices, strict=True))
    np.testing.assert_allclose(model.mass_matrix(theta), expected, atol=1e-12)


def test_composite_rigid_body_mass_matrix_equals_sum_over_links(model, rng, random_state):
    """The dynamics kernels' M (composite-rigid-body recursion) is sum J_i^T M_i J_i."""
    for _ in range(3):
        x = random_state(model, rng, speed=1.0)
        m = model.terms(x).M
        np.testing.assert_array_equal(m, m.T)
        np.testing.assert_allclose(m, model.mass_matrix(_theta(model, x)), rtol=1e-12, atol=1e-12)


def test_kinetic_energy_does_not_depend_on_base_pose(model, rng, random_state):
    x = random_state(model, rng)
    energy = model.kinetic_energy(x)
    assert energy > 0
    for _ in range(3):
        y = x.copy()
        y[:3] = rng.uniform(-50.0, 50.0, 3)
        q = rng.normal(size=4)
        y[3:7] = q / np.linalg.norm(q)
        assert model.kinetic_energy(y) == pytest.approx(energy, rel=1e-13)


def test_kinetic_energy_is_sum_of_link_energies(model, rng, random_state):
    x = random_state(model, rng)
    twist, _ = model.link_twists(_theta(model, x), _zeta(model, x))
    mi = model.params.link_mass_matrices
    expected = 0.5 * sum(v @ m @ v for v, m in zip(twist, mi, strict=True))
    assert model.kinetic_energy(x) == pytest.approx(expected, rel=1e-12)


# ------------------------------------------------------- Coriolis and the bias
def _mass_matrix_rate(model, theta, theta_dot):
    m_plus = model.mass_matrix(theta + FD_STEP * theta_dot)
    m_minus = model.mass_matrix(theta - FD_STEP * theta_dot)
    return (m_plus - m_minus) / (2 * FD_STEP)


def test_mass_matrix_rate_matches_jacobian_derivatives(model, rng, random_state):
    x = random_state(model, rng, speed=1.0)
    theta, theta_dot = _theta(model, x), _zeta(model, x)[6:]
    jac = model.link_jacobians(theta)
    djac = model.link_jacobian_derivatives(theta, theta_dot)
    mi = model.params.link_mass_matrices
    exact = sum(d.T @ m @ j + j.T @ m @ d for j, d, m in zip(jac, djac, mi, strict=True))
    np.testing.assert_allclose(_mass_matrix_rate(model, theta, theta_dot), exact, atol=1e-6)


def test_mass_matrix_rate_minus_twice_coriolis_is_skew(model, rng, random_state):
    """zeta^T (dM/dt - 2C) zeta = 0 with added mass on; here N = dM/dt - 2C is even skew."""
    assert model.params.added_mass
    for _ in range(3):
        x = random_state(model, rng, speed=1.0)
        theta, zeta = _theta(model, x), _zeta(model, x)
        n_mat = _mass_matrix_rate(model, theta, zeta[6:]) - 2.0 * model.coriolis_matrix(theta, zeta)
        scale = np.abs(n_mat).max()
        assert scale > 1.0  # the test is not vacuous
        assert abs(zeta @ n_mat @ zeta) < 1e-7 * scale
        np.testing.assert_allclose(n_mat + n_mat.T, 0.0, atol=1e-7 * scale)
        other = rng.normal(size=model.n_dof)
        assert abs(other @ n_mat @ other) < 1e-7 * scale


def test_matrix_api_agrees_with_forward_dynamics_kernel(model, rng, random_state):
    """C zeta + D zeta + g equals the bias of M zeta_dot = B u - (C + D) zeta - g."""
    for _ in range(3):
        x = random_state(model, rng, speed=1.0)
        theta, zeta = _theta(model, x), _zeta(model, x)
        u = rng.uniform(-20.0, 20.0, model.n_inputs)
        bias = (
            model.coriolis_matrix(theta, zeta) @ zeta
            + model.damping_matrix(theta, zeta) @ zeta
            + model.restoring_forces(x[: model.n_config])
        )
        np.testing.assert_allclose(model.terms(x).bias, bias, rtol=1e-10, atol=1e-10)
        lhs = model.mass_matrix(theta) @ _zeta_dot(model, x, u)
        rhs = model.actuator_matrix(theta) @ u - bias
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-9)


def test_damping_is_dissipative_and_matches_link_sum(model, rng, random_state):
    x = random_state(model, rng, speed=1.0)
    theta, zeta = _theta(model, x), _zeta(model, x)
    d = model.damping_matrix(theta, zeta)
    np.testing.assert_allclose(d, d.T, atol=1e-12)
    assert np.linalg.eigvalsh(d).min() > -1e-10
    twist, _ = model.link_twists(theta, zeta)
    p = model.params
    power = sum(
        v @ ((dl + dq * np.abs(v)) * v)
        for v, dl, dq in zip(twist, p.linear_damping, p.quadratic_damping, strict=True)
    )
    assert zeta @ d @ zeta == pytest.approx(power, rel=1e-12)
    assert power > 0


# ---------------------------------------------------------- energy and momentum
def _energy_run(model, x, seconds, dt):
    u = np.zeros(model.n_inputs)
    energies = [model.kinetic_energy(x)]
    for _ in range(round(seconds / dt)):
        x = model.step(x, u, dt)
        energies.append(model.kinetic_energy(x))
    return np.array(energies)


def test_kinetic_energy_conserved_without_damping_restoring_and_input(
    make_model, rng, random_state
):
    model = make_model(max_substep=1e-3, damping=False, restoring=False)
    assert model.params.added_mass
    x0 = random_state(model, rng, speed=0.5)
    energy0 = model.kinetic_energy(x0)
    u = np.zeros(model.n_inputs)
    x = x0
    for _ in range(10):  # 10 x 1 s, each exactly 1000 RK4 substeps of 1e-3 s
        x = model.step(x, u, 1.0)
        assert abs(model.kinetic_energy(x) - energy0) < 1e-6 * energy0
    # the run really moved: the base travelled and the velocities changed
    assert np.linalg.norm(x[:3] - x0[:3]) > 0.5
    assert np.abs(_zeta(model, x) - _zeta(model, x0)).max() > 0.05


def test_kinetic_energy_decreases_monotonically_with_damping(make_model, rng, random_state):
    model = make_model(restoring=False)
    x = random_state(model, rng, speed=0.5)
    energies = _energy_run(model, x, seconds=3.0, dt=0.01)
    assert np.all(np.diff(energies) < 0)
    assert energies[-1] < 0.9 * energies[0]


def _momentum_run(model, x, u, seconds, dt=0.01):
    out = [np.concatenate(model.momentum(x))]
    for _ in range(round(seconds / dt)):
        x = model.step(x, u, dt)
        out.append(np.concatenate(model.momentum(x)))
    return np.array(out), x


@pytest.mark.parametrize("joint_torques", [False, True])
def test_momentum_conserved_without_hydrodynamics(make_model, rng, random_state, joint_torques):
    """Free floating in vacuum: world linear and angular momentum are constant,
    also under internal (joint) torques."""
    model = make_model(max_substep=1e-3, added_mass=False, damping=False, restoring=False)
    x = random_state(model, rng, speed=0.5)
    u = np.zeros(model.n_inputs)
    if joint_torques:
        u[model.n_thrusters :] = rng.uniform(-2.0, 2.0, model.n_joints)
    history, x_end = _momentum_run(model, x, u, seconds=1.0)
    scale = np.abs(history[0]).max()
    assert scale > 1.0
    np.testing.assert_allclose(
        history, np.broadcast_to(history[0], history.shape), atol=1e-8 * scale, rtol=0
    )
    if joint_torques:  # the torques did something: the joint rates changed
        dz = _zeta(model, x_end)[6:] - _zeta(model, x)[6:]
        assert np.abs(dz).max() > 0.1


def test_momentum_changes_under_thrust(make_model, rng, random_state):
    """Control of the test above: an external force (thrust) must change the momentum."""
    model = make_model(added_mass=False, damping=False, restoring=False)
    x = random_state(model, rng, speed=0.5)
    u = np.zeros(model.n_inputs)
    u[: model.n_thrusters] = 10.0
    history, _ = _momentum_run(model, x, u, seconds=0.5)
    assert np.abs(history[-1] - history[0]).max() > 1.0


def test_fluid_impulse_conserved_with_added_mass(make_model, rng, random_state):
    """Ideal fluid (Kirchhoff): body + added-mass impulse is conserved in the world frame."""
    model = make_model(max_substep=1e-3, damping=False, restoring=False)
    x = random_state(model, rng, speed=0.5)
    u = np.zeros(model.n_inputs)
    u[model.n_thrusters :] = rng.uniform(-2.0, 2.0, model.n_joints)
    history, _ = _momentum_run(model, x, u, seconds=1.0)
    scale = np.abs(history[0]).max()
    np.testing.assert_allclose(
        history, np.broadcast_to(history[0], history.shape), atol=1e-8 * scale, rtol=0
    )


# ------------------------------------------------------------- restoring forces
def test_neutral_vehicle_has_no_restoring_force(model, rng, random_state):
    for _ in range(5):
        xi = random_state(model, rng)[: model.n_config]
        np.testing.assert_allclose(model.restoring_forces(xi), 0.0, atol=1e-10)


def _axis_quat(axis: int, angle: float) -> np.ndarray:
    q = np.zeros(4)
    q[0] = np.cos(angle / 2)
    q[1 + axis] = np.sin(angle / 2)
    return q


@pytest.mark.parametrize(("axis", "name"), [(0, "roll"), (1, "pitch")])
def test_buoyancy_above_gravity_rights_the_vehicle(make_model, axis, name):
    probe = make_model()
    cb = probe.params.centres_of_gravity + np.array([0.0, 0.0, 0.02])
    model = make_model(cb_offsets=cb)
    u = np.zeros(model.n_inputs)
    x_level = model.initial_state()
    np.testing.assert_allclose(_zeta_dot(model, x_level, u), 0.0, atol=1e-10)
    for phi in (0.2, -0.2):
        x = model.initial_state(q=_axis_quat(axis, phi))
        omega_dot = _zeta_dot(model, x, u)[3 + axis]
        assert np.sign(omega_dot) == -np.sign(phi), f"{name} {phi}: {omega_dot}"
        # generalised restoring moment (LHS sign) has the sign of the tilt
        assert np.sign(model.restoring_forces(x[: model.n_config])[3 + axis]) == np.sign(phi)


def test_heavy_vehicle_sinks(make_model, rng):
    probe = make_model()
    p = probe.params
    model = make_model(link_masses=1.05 * p.rho * p.link_volumes)
    u = np.zeros(model.n_inputs)
    for theta in (np.zeros(model.n_joints), 0.3 * rng.uniform(-1, 1, model.n_joints)):
        x = model.initial_state(p=(0.0, 0.0, -10.0), theta=theta)
        zd = _zeta_dot(model, x, u)
        # at zeta = 0 every link origin accelerates with J_i zeta_dot; world heave < 0
        poses = model.link_poses(x[: model.n_config])
        accel = np.einsum("irc,c->ir", model.link_jacobians(theta), zd)
        world_heave = np.einsum("ij,ij->i", poses[:, 2, :3], accel[:, :3])
        assert zd[2] < 0
        assert np.all(world_heave < 0)
        # the net weight of the vehicle, (m - rho V) g, acts downwards
        net = ((model.params.masses - p.rho * p.link_volumes) * p.gravity).sum()
        assert model.restoring_forces(x[: model.n_config])[2] == pytest.approx(net, rel=1e-10)


# ------------------------------------------------------------ actuator matrix
def test_actuation_index_vanishes_when_straight(default_model):
    b0 = default_model.actuator_matrix(np.zeros(8))
    assert abs(np.linalg.det(b0 @ b0.T)) < 1e-12
    b1 = default_model.actuator_matrix(np.array([np.pi / 6, 0.0] * 4))
    assert np.linalg.det(b1 @ b1.T) == pytest.approx(0.2095, abs=1e-3)  # docs/vehicle.md


def test_actuator_matrix_columns(model, rng, random_state):
    theta = _theta(model, random_state(model, rng))
    b = model.actuator_matrix(theta)
    p, n = model.n_thrusters, model.n_joints
    assert b.shape == (6 + n, p + n)
    np.testing.assert_array_equal(b[:, p:], np.vstack([np.zeros((6, n)), np.eye(n)]))
    jac = model.link_jacobians(theta)
    prm = model.params
    for k in range(p):
        beta, r = prm.thruster_directions[k], prm.thruster_positions[k]
        expected = jac[prm.thruster_links[k]].T @ np.r_[beta, np.cross(r, beta)]
        np.testing.assert_allclose(b[:, k], expected, atol=1e-13)


# ------------------------------------------------------------- control affine
def test_dynamics_equals_control_affine_split(model, rng, random_state):
    for _ in range(3):
        x = random_state(model, rng, speed=1.0)
        u = rng.uniform(-50.0, 50.0, model.n_inputs)
        f, g = model.control_affine(x)
        assert f.shape == (model.n_state,) and g.shape == (model.n_state, model.n_inputs)
        np.testing.assert_allclose(f + g @ u, model.dynamics(x, u), rtol=1e-9, atol=1e-9)
        assert not np.any(g[: model.n_config])
        terms = model.terms(x)
        np.testing.assert_allclose(terms.zeta_input, np.linalg.solve(terms.M, terms.B), atol=1e-12)
        np.testing.assert_allclose(terms.M @ terms.zeta_drift, -terms.bias, atol=1e-9)
        np.testing.assert_allclose(terms.M, model.mass_matrix(_theta(model, x)), atol=1e-13)
        np.testing.assert_allclose(
            terms.link_poses, model.link_poses(x[: model.n_config]), atol=1e-13
        )


def test_kinematic_part_of_dynamics(model, rng, random_state):
    x = random_state(model, rng, speed=1.0)
    xdot = model.dynamics(x, np.zeros(model.n_inputs))
    expected = model.kinematic_jacobian(x[3:7]) @ _zeta(model, x)
    np.testing.assert_allclose(xdot[: model.n_config], expected, atol=1e-14)


# ----------------------------------------------------------------- integrators
def _final_state(model, x, u, seconds):
    return model.step(x, u, seconds)


@pytest.mark.parametrize(("integrator", "order_ratio"), [("rk4", 10.0), ("bs3", 5.0)])
def test_integrators_converge_at_their_order(
    make_model, rng, random_state, integrator, order_ratio
):
    """Error vs a fine RK4 reference; halving the step divides it by ~2^order (16, 8).

    Steps of 20, 10, 5 ms over 0.5 s are in the asymptotic range (the light coupling
    links make 0.1 s steps too coarse); the reference uses 0.25 ms.
    """
    probe = make_model()
    cb = probe.params.centres_of_gravity + np.array([0.0, 0.0, 0.02])
    params = dict(damping=False, cb_offsets=cb)  # |V| V damping is not smooth at V = 0
    x = random_state(probe, rng, speed=0.3)
    u = rng.uniform(-5.0, 5.0, probe.n_inputs)
    reference = make_model(max_substep=2.5e-4, **params).step(x, u, 0.5)
    errors = []
    for h in (0.02, 0.01, 0.005):
        out = make_model(max_substep=h, integrator=integrator, **params).step(x, u, 0.5)
        assert np.linalg.norm(out[3:7]) == pytest.approx(1.0, abs=1e-14)
        errors.append(np.abs(out - reference).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] > 1e-10, "errors fell to round-off; the test would be vacuous"
    nominal = 16.0 if integrator == "rk4" else 8.0
    assert np.all(ratios > order_ratio), f"{integrator} errors {errors}, ratios {ratios}"
    assert np.all(ratios < 1.5 * nominal), f"{integrator} errors {errors}, ratios {ratios}"


def test_step_splits_into_equal_substeps(make_model, rng, random_state):
    model = make_model(max_substep=0.01)
    x = random_state(model, rng)
    u = rng.uniform(-10.0, 10.0, model.n_inputs)
    y = x
    for _ in range(5):
        y = model.step(y, u, 0.01)
    np.testing.assert_allclose(model.step(x, u, 0.05), y, atol=1e-13)


def test_step_does_not_mutate_its_arguments(make_model, rng, random_state):
    """step, dynamics and terms leave x and u as they were (bit for bit), also for views."""
    model = make_model(max_substep=0.01)
    x = random_state(model, rng, speed=0.5)
    x[3:7] *= 2.0  # a non-unit quaternion: the step normalises its own copy only
    u = rng.uniform(-10.0, 10.0, model.n_inputs)
    x_before, u_before = x.copy(), u.copy()
    y = model.step(x, u, 0.05)
    assert not np.shares_memory(y, x)
    assert np.abs(y - x).max() > 1e-6  # the state did move
    np.testing.assert_array_equal(x, x_before)
    np.testing.assert_array_equal(u, u_before)
    model.dynamics(x, u)
    model.terms(x)
    np.testing.assert_array_equal(x, x_before)
    np.testing.assert_array_equal(u, u_before)
    big = np.concatenate([x, u])  # views into one buffer
    model.step(big[: x.size], big[x.size :], 0.05)
    np.testing.assert_array_equal(big, np.concatenate([x_before, u_before]))


def test_quaternion_stays_unit_along_a_rollout(make_model, rng, random_state):
    for integrator in ("rk4", "bs3"):
        model = make_model(integrator=integrator, max_substep=0.01)
        x = random_state(model, rng, speed=1.0)
        x[3:7] *= 3.0  # a non-unit quaternion is accepted and normalised by the step
        u = rng.uniform(-20.0, 20.0, model.n_inputs)
        for _ in range(20):
            x = model.step(x, u, 0.1)
            assert np.linalg.norm(x[3:7]) == pytest.approx(1.0, abs=1e-14)


def test_diverging_integration_raises_non_finite_error(make_model, rng, random_state):
    """A far too large substep blows up; the user gets NonFiniteError, not a LinAlgError."""
    model = make_model(max_substep=0.5)
    x = random_state(model, rng, speed=3.0)
    u = np.full(model.n_inputs, model.params.input_limit)
    with pytest.raises(NonFiniteError, match="max_substep"):
        for _ in range(200):
            x = model.step(x, u, 0.5)


# ------------------------------------------------------------------- bad input
def test_state_and_input_validation(model):
    x = model.initial_state()
    u = np.zeros(model.n_inputs)
    with pytest.raises(InputShapeError):
        model.dynamics(x[:-1], u)
    with pytest.raises(InputShapeError):
        model.dynamics(x, np.zeros(model.n_inputs + 1))
    with pytest.raises(InputShapeError):
        model.step(x.reshape(1, -1), u, 0.01)
    with pytest.raises(InputShapeError):
        model.mass_matrix(np.zeros(model.n_joints - 1))
    for bad in (np.nan, np.inf, -np.inf):
        bad_x = x.copy()
        bad_x[-1] = bad
        bad_u = u.copy()
        bad_u[0] = bad
        calls = [
            (model.dynamics, bad_x, u),
            (model.dynamics, x, bad_u),
            (model.step, bad_x, u, 0.01),
            (model.step, x, bad_u, 0.01),
            (model.terms, bad_x),
            (model.control_affine, bad_x),
            (model.kinetic_energy, bad_x),
            (model.momentum, bad_x),
            (model.mass_matrix, np.full(model.n_joints, bad)),
            (model.coriolis_matrix, np.zeros(model.n_joints), bad_x[model.n_config :]),
            (model.damping_matrix, np.zeros(model.n_joints), bad_x[model.n_config :]),
            (model.actuator_matrix, np.full(model.n_joints, bad)),
            (model.restoring_forces, np.r_[bad, x[1 : model.n_config]]),
        ]
        for fn, *args in calls:
            with pytest.raises(NonFiniteError):
                fn(*args)
    zero_q = x.copy()
    zero_q[3:7] = 0.0
    with pytest.raises(NonFiniteError):
        model.dynamics(zero_q, u)
    with pytest.raises(NonFiniteError):
        model.step(zero_q, u, 0.01)
    with pytest.raises(NonFiniteError):
        model.restoring_forces(zero_q[: model.n_config])


def test_exceptions_are_package_errors_and_value_errors(model):
    with pytest.raises(AIAUVError):
        model.dynamics(np.zeros(3), np.zeros(model.n_inputs))
    with pytest.raises(ValueError):
        model.dynamics(np.zeros(3), np.zeros(model.n_inputs))


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan, np.inf])
def test_step_rejects_bad_time_step(model, dt):
    with pytest.raises(ConfigurationError):
        model.step(model.initial_state(), np.zeros(model.n_inputs), dt)


@pytest.mark.parametrize(
    "kwargs", [{"max_substep": 0.0}, {"max_substep": -1.0}, {"integrator": "euler"}]
)
def test_model_rejects_bad_configuration(kwargs):
    with pytest.raises(ConfigurationError):
        AIAUV(**kwargs)
