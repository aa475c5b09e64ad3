"""Ocean current in the model: still water bit for bit, Galilean invariance, drift, energy.

Also the parameter perturbations of a mismatched plant and the current models.
"""

from pathlib import Path

import numpy as np
import pytest

from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError, ParameterError
from aiauv_gym.model import AIAUV, ConstantCurrent, GaussMarkovCurrent, VehicleParams
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model.current import as_current_model
from aiauv_gym.model.kinematics import quat_to_rot

GOLDEN = Path(__file__).parent / "data" / "golden_dynamics_v0.npz"
MAKERS = {"eelume": VehicleParams.eelume, "three_link": VehicleParams.three_link}


def _current_twist(model: AIAUV, x: np.ndarray, current: np.ndarray) -> np.ndarray:
    """zeta of a vehicle moving with the water: base velocity R^T v_c, no rotation."""
    zeta = np.zeros(model.n_dof)
    zeta[:3] = quat_to_rot(x[3:7] / np.linalg.norm(x[3:7])).T @ current
    return zeta


def _relative_energy(model: AIAUV, x: np.ndarray, current: np.ndarray) -> float:
    zr = x[model.n_config :] - _current_twist(model, x, current)
    return 0.5 * float(zr @ model.mass_matrix(x[7 : model.n_config]) @ zr)


# ------------------------------------------------------------- still water
@pytest.mark.parametrize("name", list(MAKERS))
@pytest.mark.parametrize("variant", ["full", "no_restoring"])
def test_zero_current_reproduces_the_current_free_model_bit_for_bit(name, variant):
    """Golden data written by the model before currents existed (tests/data/make_golden_*).

    Since the kernels build M by the composite-rigid-body recursion, sum the bias
    J_i^T w_i by the backward recursion and solve M zeta_dot = B u - bias by a Cholesky
    factorisation instead of LAPACK's LU (issue 8, speed), x_dot, the bias and the
    trajectory differ from the golden data at round-off only: x_dot and the bias to
    rtol 1e-12 (atol 1e-14), each step of the trajectory from its golden start to
    rtol 1e-11 (atol 1e-12). The zero current still
    reproduces the current-free model bit for bit (whole trajectories).
    """
    golden = np.load(GOLDEN)
    key = f"{name}_{variant}"
    params = MAKERS[name](**({"restoring": False} if variant == "no_restoring" else {}))
    runs = []
    for model in (
        AIAUV(params, max_substep=0.025),
        AIAUV(params, max_substep=0.025, current=np.zeros(3)),
    ):
        x0, us = golden[key + "_x0"], golden[key + "_u"]
        xdot = model.dynamics(x0, us[0])
        np.testing.assert_allclose(xdot, golden[key + "_xdot"], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(
            model.terms(x0).bias, golden[key + "_bias"], rtol=1e-12, atol=1e-14
        )
        traj = golden[key + "_traj"]
        # one step at a time from the golden states: over the whole trajectory the
        # round-off differences grow (up to 1e-6 after 40 steps of large random inputs);
        # one 0.1-s step is 16 solves with M (condition number ~4e3), hence 1e-11
        steps = np.array([model.step(x, u, 0.1) for x, u in zip(traj[:-1], us, strict=True)])
        np.testing.assert_allclose(steps, traj[1:], rtol=1e-11, atol=1e-12)
        xs = [x0]
        for u in us:
            xs.append(model.step(xs[-1], u, 0.1))
        runs.append((xdot, np.array(xs)))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert np.array_equal(runs[0][1], runs[1][1])


def test_set_current_back_to_zero_is_still_water_again(default_model, rng, random_state):
    x = random_state(default_model, rng)
    u = rng.uniform(-10, 10, default_model.n_inputs)
    ref = default_model.dynamics(x, u)
    model = AIAUV(default_model.params, current=(0.3, -0.1, 0.05))
    assert not np.array_equal(model.dynamics(x, u), ref)
    model.set_current(np.zeros(3))
    assert np.array_equal(model.dynamics(x, u), ref)
    assert np.array_equal(model.current, np.zeros(3))


def test_current_is_the_last_entry_of_the_packed_parameters(default_model):
    pk = dyn.pack_params(default_model.params)
    assert len(pk) == dyn.CURRENT + 1
    assert pk[dyn.CURRENT].shape == (3,)
    assert np.array_equal(pk[dyn.ADDED_MASS], default_model.params.added_mass_matrices)
    model = AIAUV(current=(0.1, 0.2, 0.3))
    assert np.array_equal(model._pk[dyn.CURRENT], [0.1, 0.2, 0.3])


@pytest.mark.parametrize("bad", [(0.1, 0.2), "north", (np.nan, 0.0, 0.0)])
def test_bad_current_raises(default_model, bad):
    model = AIAUV(default_model.params)
    with pytest.raises((InputShapeError, NonFiniteError, ValueError)):
        model.set_current(bad)
    with pytest.raises(ConfigurationError):
        as_current_model(bad)


# --------------------------------------------------------------- physics
def test_constant_current_is_a_galilean_change_of_frame(make_model, rng, random_state):
    """Relative to the water the motion obeys the still-water equations exactly.

    The two runs differ by RK4 error only (O(h^4): 1.8e-6, 1.1e-7, 6.9e-9 at h = 5, 2.5,
    1.25 ms, checked by hand); dropping one current term (-M_A dV_c/dt or -v_c x p_A)
    gives errors of 7e-5 to 2e-3 here (checked by hand too).

    Same start pose, the still-water run with zeta_r and the current run with
    zeta_r + zeta_c: the poses differ by v_c t, the relative twists agree.
    """
    still = make_model(max_substep=0.005)
    c = np.array([0.35, -0.2, 0.1])
    moving = AIAUV(still.params, max_substep=0.005, current=c)
    x_still = random_state(still, rng, speed=0.4)
    x_cur = x_still.copy()
    x_cur[still.n_config :] += _current_twist(still, x_still, c)
    u = rng.uniform(-5, 5, still.n_inputs)
    n_c = still.n_config
    for k in range(1, 31):
        x_still = still.step(x_still, u, 0.1)
        x_cur = moving.step(x_cur, u, 0.1)
        t = 0.1 * k
        np.testing.assert_allclose(x_cur[:3] - c * t, x_still[:3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(x_cur[3:n_c], x_still[3:n_c], rtol=0, atol=1e-6)
        rel = x_cur[n_c:] - _current_twist(still, x_cur, c)
        np.testing.assert_allclose(rel, x_still[n_c:], rtol=0, atol=1e-6)
    assert np.linalg.norm(x_cur[:3] - x_still[:3]) > 1.0  # the current did move it


def test_neutrally_buoyant_vehicle_drifts_with_a_constant_current(default_model):
    """Zero input from rest: every link's velocity relative to the water decays to zero."""
    params = default_model.params
    assert np.allclose(params.masses, params.rho * params.link_volumes)  # neutral
    c = np.array([0.25, 0.15, -0.05])
    model = AIAUV(params, max_substep=0.025, current=c)
    x = model.initial_state(p=(1.0, 2.0, -10.0), theta=np.array([0.4, 0.1] * 4))
    u = np.zeros(model.n_inputs)

    def rel_speed(x):
        poses = model.link_poses(x[: model.n_config])
        twists, _ = model.link_twists(x[7 : model.n_config], x[model.n_config :])
        world = np.einsum("lij,lj->li", poses[:, :3, :3], twists[:, :3])
        return float(np.max(np.linalg.norm(world - c, axis=1))), twists

    start, _ = rel_speed(x)
    energies = []
    for _ in range(1500):  # 150 s
        x = model.step(x, u, 0.1)
        energies.append(_relative_energy(model, x, c))
    end, twists = rel_speed(x)
    assert start == pytest.approx(np.linalg.norm(c))
    assert end < 0.02 * start, (start, end)
    assert np.max(np.abs(twists[:, 3:])) < 1e-3  # no rotation left
    assert np.all(np.diff(energies) <= 1e-12)


@pytest.mark.parametrize("damping", [True, False])
def test_energy_of_the_relative_motion(make_model, rng, random_state, damping):
    """E_r = 0.5 zeta_r^T M zeta_r: strictly decreasing with damping, conserved without.

    Restoring forces off (their potential would enter the balance), input zero.
    """
    model = make_model(max_substep=0.005, restoring=False, damping=damping)
    c = np.array([-0.3, 0.2, 0.15])
    model.set_current(c)
    x = random_state(model, rng, speed=0.5)
    energies = [_relative_energy(model, x, c)]
    for _ in range(100):
        x = model.step(x, np.zeros(model.n_inputs), 0.05)
        energies.append(_relative_energy(model, x, c))
    energies = np.array(energies)
    if damping:
        assert np.all(np.diff(energies) < 0)
        assert energies[-1] < 0.9 * energies[0]
    else:
        assert np.max(np.abs(energies - energies[0])) < 1e-6 * max(energies[0], 1.0)


def test_current_speeds_up_the_vehicle_in_its_direction(default_model):
    """Damping pushes a vehicle at rest along the current (first step)."""
    c = np.array([0.0, 0.4, 0.0])
    model = AIAUV(default_model.params, current=c)
    x = model.initial_state(theta=np.array([0.5, 0.0] * 4))
    xdot = model.dynamics(x, np.zeros(model.n_inputs))
    assert xdot[model.n_config + 1] > 0  # base sway acceleration along +y (yaw 0)


# ---------------------------------------------------------- perturbations
def test_default_perturbation_is_the_nominal_model_bit_for_bit(default_model, rng, random_state):
    x = random_state(default_model, rng)
    u = rng.uniform(-20, 20, default_model.n_inputs)
    plant = AIAUV(default_model.params.perturbed())
    assert np.array_equal(plant.dynamics(x, u), default_model.dynamics(x, u))


def test_thruster_gains_and_failure_scale_the_actuator_columns(default_model, rng):
    theta = rng.uniform(-0.5, 0.5, default_model.n_joints)
    p = default_model.n_thrusters
    gains = np.linspace(0.8, 1.2, p)
    plant = AIAUV(default_model.params.perturbed(thruster_gains=gains, failed_thrusters=[2]))
    b_nom = default_model.actuator_matrix(theta)
    b = plant.actuator_matrix(theta)
    expected = gains.copy()
    expected[2] = 0.0
    np.testing.assert_allclose(b[:, :p], b_nom[:, :p] * expected, atol=1e-14)
    np.testing.assert_array_equal(b[:, p:], b_nom[:, p:])
    assert np.all(b[:, 2] == 0.0)


def test_mass_mismatch_keeps_or_breaks_neutral_buoyancy(default_model):
    xi = default_model.initial_state(theta=np.zeros(8))[: default_model.n_config]
    heavy = AIAUV(default_model.params.perturbed(mass=1.2))
    np.testing.assert_allclose(heavy.restoring_forces(xi), 0.0, atol=1e-12)
    assert np.trace(heavy.mass_matrix(xi[7:])) > np.trace(default_model.mass_matrix(xi[7:]))
    payload = AIAUV(default_model.params.perturbed(mass=1.2, neutral_buoyancy=False))
    weight = 0.2 * float(np.sum(default_model.params.masses)) * default_model.params.gravity
    # left-hand side g(xi): net weight points down (-z) so +weight on the heave row
    assert payload.restoring_forces(xi)[2] == pytest.approx(weight, rel=1e-9)


def test_damping_and_added_mass_factors(default_model):
    p = default_model.params.perturbed(added_mass=0.5, damping=2.0)
    np.testing.assert_allclose(p.quadratic_damping, 2.0 * default_model.params.quadratic_damping)
    np.testing.assert_allclose(
        p.added_mass_matrices, 0.5 * default_model.params.added_mass_matrices, rtol=1e-12
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass": -1.0},
        {"damping": np.nan},
        {"added_mass": -0.1},
        {"failed_thrusters": [7]},
        {"thruster_gains": -1.0},
    ],
)
def test_bad_perturbations_raise(default_model, kwargs):
    with pytest.raises(ParameterError):
        default_model.params.perturbed(**kwargs)


# ---------------------------------------------------------- current models
def test_constant_current_model():
    model = ConstantCurrent((0.1, 0.0, 0.0))
    model.reset(np.random.default_rng(0))
    model.step(10.0)
    assert np.array_equal(model.velocity, [0.1, 0.0, 0.0])
    assert as_current_model((0.0, 0.0, 0.0)) is None
    assert as_current_model(ConstantCurrent(np.zeros(3))) is None
    assert isinstance(as_current_model([0.2, 0, 0]), ConstantCurrent)


def test_gauss_markov_current_statistics_and_bounds():
    """Stationary mean and std, lag correlation exp(-dt/T), saturation respected."""
    gm = GaussMarkovCurrent(
        mean_speed=0.3,
        speed_std=0.05,
        speed_time_constant=20.0,
        speed_bounds=(0.0, 0.38),
        mean_direction=1.0,
        direction_std=0.1,
        direction_time_constant=50.0,
    )
    gm.reset(np.random.default_rng(3))
    dt, n = 1.0, 40000
    speeds, dirs = np.empty(n), np.empty(n)
    for k in range(n):
        gm.step(dt)
        speeds[k], dirs[k] = gm.speed, gm.direction
    assert speeds.max() <= 0.38 and speeds.min() >= 0.0
    assert np.mean(dirs) == pytest.approx(1.0, abs=0.02)
    assert np.std(dirs) == pytest.approx(0.1, rel=0.1)
    d = dirs - dirs.mean()
    lag1 = float(d[:-1] @ d[1:] / (d @ d))
    assert lag1 == pytest.approx(np.exp(-dt / 50.0), abs=0.01)
    v = gm.velocity
    assert np.linalg.norm(v) == pytest.approx(gm.speed)
    assert np.arctan2(v[1], v[0]) == pytest.approx(gm.direction)


def test_gauss_markov_current_is_reproducible():
    def run(seed):
        gm = GaussMarkovCurrent()
        gm.reset(np.random.default_rng(seed))
        out = []
        for _ in range(50):
            gm.step(0.1)
            out.append(gm.velocity)
        return np.array(out)

    assert np.array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"speed_std": -0.1},
        {"speed_time_constant": 0.0},
        {"speed_bounds": (0.5, 0.1)},
        {"mean_speed": 2.0},
    ],
)
def test_gauss_markov_bad_config_raises(kwargs):
    with pytest.raises(ConfigurationError):
        GaussMarkovCurrent(**kwargs)
