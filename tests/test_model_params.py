"""Vehicle parameters: derived quantities against independent formulas, and validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aiauv_gym.errors import AIAUVError, ParameterError
from aiauv_gym.model import AIAUV, VehicleParams

RHO, RADIUS = 1026.0, 0.085


# ------------------------------------------------------------ the default vehicle
def test_eelume_matches_vehicle_sheet():
    p = VehicleParams.eelume()
    assert (p.n_links, p.n_joints, p.n_thrusters) == (9, 8, 7)
    np.testing.assert_allclose(
        p.link_lengths, [0.620, 0.104, 0.584, 0.104, 0.726, 0.104, 0.584, 0.104, 0.370]
    )
    np.testing.assert_allclose(
        p.link_volumes * 1e3, [14.3, 6.0, 12.7, 6.0, 9.8, 6.0, 12.7, 6.0, 7.8]
    )
    assert p.radius == RADIUS and p.rho == RHO and p.gravity == 9.81
    z, y = [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]
    np.testing.assert_array_equal(p.joint_axes, [z, y, z, y, z, y, z, y])
    np.testing.assert_allclose(p.joint_limits, np.tile(np.deg2rad([-60.0, 60.0]), (8, 1)))
    np.testing.assert_array_equal(p.thruster_links, [2, 2, 4, 4, 4, 6, 6])  # links 3, 5, 7
    np.testing.assert_allclose(
        p.thruster_positions[:, 0], [0.237, 0.347, 0.278, 0.383, 0.488, 0.237, 0.347]
    )
    assert p.input_limit == 50.0


def test_masses_are_neutrally_buoyant_and_centred(vehicle_params):
    p = vehicle_params
    np.testing.assert_allclose(p.masses, RHO * p.link_volumes, rtol=1e-15)
    mid = np.zeros((p.n_links, 3))
    mid[:, 0] = p.link_lengths / 2
    np.testing.assert_array_equal(p.centres_of_gravity, mid)
    np.testing.assert_array_equal(p.centres_of_buoyancy, mid)
    heavy = p.with_(link_masses=2.0 * p.masses)
    np.testing.assert_allclose(heavy.masses, 2.0 * RHO * p.link_volumes)


def _cylinder_inertia_by_quadrature(m: float, r: float, ell: float) -> np.ndarray:
    """Inertia about the centre of a solid cylinder along x, integrated numerically."""
    xs, wx = np.polynomial.legendre.leggauss(8)
    rs, wr = np.polynomial.legendre.leggauss(8)
    xs, rs = xs * ell / 2, (rs + 1) * r / 2
    wx, wr = wx * ell / 2, wr * r / 2
    phis = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
    density = m / (np.pi * r**2 * ell)
    inertia = np.zeros((3, 3))
    for x, a in zip(xs, wx, strict=True):
        for rad, b in zip(rs, wr, strict=True):
            for phi in phis:
                pt = np.array([x, rad * np.cos(phi), rad * np.sin(phi)])
                dv = a * b * rad * (2 * np.pi / phis.size)
                inertia += density * dv * (pt @ pt * np.eye(3) - np.outer(pt, pt))
    return inertia


def test_rigid_inertia_is_a_solid_cylinder(vehicle_params):
    p = vehicle_params
    for i in range(p.n_links):
        m, ell = p.masses[i], p.link_lengths[i]
        expected = _cylinder_inertia_by_quadrature(m, p.radius, ell)
        np.testing.assert_allclose(p.rigid_inertias_cg[i], expected, rtol=1e-10, atol=1e-14)
        # about the link origin: parallel-axis theorem with the CG at l/2
        mr = p.rigid_mass_matrices[i]
        rg = p.centres_of_gravity[i]
        parallel = expected + m * (rg @ rg * np.eye(3) - np.outer(rg, rg))
        np.testing.assert_allclose(mr[3:, 3:], parallel, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(mr[:3, :3], m * np.eye(3))
        # first moment: momentum of a pure rotation is omega x (m r_g) -> -m S(r_g)
        omega = np.array([0.3, -0.2, 0.5])
        np.testing.assert_allclose(mr[:3, 3:] @ omega, np.cross(omega, m * rg), atol=1e-14)
        np.testing.assert_allclose(mr, mr.T, atol=1e-15)


def _strip_added_mass(ell: float, r: float, rho: float, surge: float) -> np.ndarray:
    """Strip theory: each slice dx at x has sway/heave added mass rho pi r^2 dx."""
    xs, ws = np.polynomial.legendre.leggauss(6)
    xs, ws = (xs + 1) * ell / 2, ws * ell / 2
    out = np.zeros((6, 6))
    for x, w in zip(xs, ws, strict=True):
        s = np.zeros((2, 6))  # slice velocity (y, z) from the link twist (v, omega)
        s[0, 1], s[0, 5] = 1.0, x
        s[1, 2], s[1, 4] = 1.0, -x
        out += w * rho * np.pi * r**2 * s.T @ s
    out[0, 0] = surge
    return out


def test_added_mass_is_strip_theory_with_ten_percent_surge(vehicle_params):
    p = vehicle_params
    ma = p.added_mass_matrices
    for i in range(p.n_links):
        np.testing.assert_allclose(ma[i], ma[i].T, atol=0)
        assert np.linalg.eigvalsh(ma[i]).min() > -1e-12
        assert ma[i][0, 0] == pytest.approx(0.1 * p.masses[i], rel=1e-12)
        expected = _strip_added_mass(p.link_lengths[i], p.radius, p.rho, 0.1 * p.masses[i])
        np.testing.assert_allclose(ma[i], expected, rtol=1e-12, atol=1e-12)
    assert not np.any(p.with_(added_mass=False).added_mass_matrices)
    np.testing.assert_allclose(p.link_mass_matrices, p.rigid_mass_matrices + ma)
    doubled = p.with_(added_mass_coefficient=2.0).added_mass_matrices
    np.testing.assert_allclose(doubled, 2.0 * ma)


def test_damping_coefficients_are_strip_theory(vehicle_params):
    p = vehicle_params
    r, ell = p.radius, p.link_lengths
    quad = p.quadratic_damping
    np.testing.assert_allclose(quad[:, 0], 0.5 * RHO * 0.03 * 2 * np.pi * r * ell)
    np.testing.assert_allclose(quad[:, 1], 0.5 * RHO * 1.0 * 2 * r * ell)
    np.testing.assert_allclose(quad[:, 2], quad[:, 1])
    # pitch/yaw: integral over the link of the cross-flow drag of a slice at x, times x
    xs, ws = np.polynomial.legendre.leggauss(8)
    for i, li in enumerate(ell):
        x, w = (xs + 1) * li / 2, ws * li / 2
        moment = np.sum(w * 0.5 * RHO * 1.0 * 2 * r * x**3)
        assert quad[i, 4] == pytest.approx(moment, rel=1e-12)
        assert quad[i, 5] == pytest.approx(moment, rel=1e-12)
    assert not np.any(quad[:, 3])
    lin = p.linear_damping
    np.testing.assert_allclose(lin[:, [0, 1, 2, 4, 5]], 0.1 * quad[:, [0, 1, 2, 4, 5]])
    np.testing.assert_allclose(lin[:, 3], 0.1 * quad[:, 0] * r**2)
    off = p.with_(damping=False)
    assert not np.any(off.quadratic_damping) and not np.any(off.linear_damping)


def test_thruster_wrenches(vehicle_params):
    p = vehicle_params
    w = p.thruster_wrenches
    assert w.shape == (p.n_thrusters, 6)
    for k in range(p.n_thrusters):
        d, r = p.thruster_directions[k], p.thruster_positions[k]
        np.testing.assert_array_equal(w[k, :3], d)
        np.testing.assert_allclose(
            w[k, 3:],
            [r[1] * d[2] - r[2] * d[1], r[2] * d[0] - r[0] * d[2], r[0] * d[1] - r[1] * d[0]],
        )


@pytest.mark.parametrize("n_joints", [4, 16])
def test_chain_builds_valid_models(n_joints):
    p = VehicleParams.chain(n_joints)
    assert p.n_joints == n_joints and p.n_links == n_joints + 1
    assert p.n_thrusters == 3 * len(range(1, n_joints + 1, 3))
    model = AIAUV(p)
    rng = np.random.default_rng(n_joints)
    theta = rng.uniform(-0.9, 0.9, n_joints)
    m = model.mass_matrix(theta)
    assert m.shape == (6 + n_joints, 6 + n_joints)
    assert np.linalg.eigvalsh(m).min() > 0
    x = model.initial_state(theta=theta, zeta=rng.uniform(-0.3, 0.3, 6 + n_joints))
    xdot = model.dynamics(x, rng.uniform(-10, 10, model.n_inputs))
    assert xdot.shape == (model.n_state,) and np.all(np.isfinite(xdot))
    np.testing.assert_allclose(model.restoring_forces(x[: model.n_config]), 0.0, atol=1e-10)


# ----------------------------------------------------------------- immutability
def test_params_are_frozen():
    p = VehicleParams.eelume()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.radius = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        p.link_lengths[0] = 1.0
    q = p.with_(damping=False)
    assert q.damping is False and p.damping is True
    np.testing.assert_array_equal(q.link_lengths, p.link_lengths)


# ------------------------------------------------------------------- validation
def _lengths_with(value):
    lengths = np.array(VehicleParams.eelume().link_lengths)
    lengths[3] = value
    return lengths


BAD_OVERRIDES = {
    "negative mass": {"link_masses": np.r_[-1.0, np.ones(8)]},
    "zero mass": {"link_volumes": np.r_[0.0, np.ones(8) * 1e-3]},
    "negative volume": {"link_volumes": np.r_[-1e-3, np.ones(8) * 1e-3]},
    "negative length": {"link_lengths": _lengths_with(-0.1)},
    "zero length": {"link_lengths": _lengths_with(0.0)},
    "nan length": {"link_lengths": _lengths_with(np.nan)},
    "negative radius": {"radius": -0.085},
    "zero radius": {"radius": 0.0},
    "nan radius": {"radius": float("nan")},
    "inf radius": {"radius": float("inf")},
    "nan rho": {"rho": float("nan")},
    "negative gravity": {"gravity": -9.81},
    "nan drag": {"drag_coefficient": float("nan")},
    "negative drag": {"drag_coefficient": -1.0},
    "negative input limit": {"input_limit": -1.0},
    "non-unit axis": {"joint_axes": [[0.0, 0.0, 1.1]] + [[0.0, 1.0, 0.0]] * 7},
    "zero axis": {"joint_axes": [[0.0, 0.0, 0.0]] * 8},
    "non-unit thrust": {"thruster_directions": [[0.0, 0.0, 2.0]] * 7},
    "lower == upper": {"joint_limits": [[0.5, 0.5]] * 8},
    "lower > upper": {"joint_limits": [[1.0, -1.0]] * 8},
    "thruster link -1": {"thruster_links": [-1, 2, 4, 4, 4, 6, 6]},
    "thruster link 9": {"thruster_links": [2, 2, 4, 4, 4, 6, 9]},
    "fractional thruster link": {"thruster_links": [2, 2, 4, 4, 4, 6, 6.5]},
    "wrong axes shape": {"joint_axes": [[0.0, 0.0, 1.0]] * 7},
    "wrong limits shape": {"joint_limits": [[-1.0, 1.0]] * 9},
    "wrong volume shape": {"link_volumes": np.ones(8) * 1e-3},
    "wrong cg shape": {"cg_offsets": np.zeros((9, 2))},
    "wrong thruster shape": {"thruster_positions": np.zeros((6, 3))},
    "one link": {"link_lengths": [0.5]},
}


@pytest.mark.parametrize("overrides", BAD_OVERRIDES.values(), ids=list(BAD_OVERRIDES))
def test_bad_parameters_raise_parameter_error(overrides):
    with pytest.raises(ParameterError) as info:
        VehicleParams.eelume(**overrides)
    assert isinstance(info.value, AIAUVError) and isinstance(info.value, ValueError)
    assert str(info.value)  # the message says what was wrong


def test_bad_parameters_via_with_are_rejected():
    with pytest.raises(ParameterError):
        VehicleParams.three_link().with_(radius=-1.0)


@pytest.mark.parametrize("n_joints", [0, -3])
def test_chain_rejects_no_joints(n_joints):
    with pytest.raises(ParameterError):
        VehicleParams.chain(n_joints)
