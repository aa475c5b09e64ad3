"""SafetyFilter(robust=True): station keeping against the estimated current, computed margins."""

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import VehicleParams
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import RobustSpec, SafetyFilter
from aiauv_gym.wrappers.certificate import predict
from aiauv_gym.wrappers.falsifier import attack
from aiauv_gym.wrappers.robust import (
    error_tube,
    hold_backup_input,
    hold_decay_shapes,
    hold_error,
    hold_error_tube,
    hold_input,
    station_input,
)

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"
DIAGONAL = 0.3 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])


def mk(**kw):
    return gym.make(REACH, action_mode="inputs", **kw)


def _mismatch():
    return VehicleParams.eelume().perturbed(
        mass=1.2, added_mass=1.2, damping=0.8, thruster_gains=0.8
    )


@pytest.mark.parametrize(
    "condition", ["current", "mismatch"], ids=["current 0.3 m/s", "mismatch +20 %"]
)
@pytest.mark.parametrize("adversary", ["bang_bang", "toward_nearest", "pump"])
def test_robust_falsifier_subset_finds_no_violation(condition, adversary):
    kw = {"current": tuple(DIAGONAL)} if condition == "current" else {"plant_params": _mismatch()}
    env = SafetyFilter(mk(**kw), robust=True)
    res = attack(env, adversary, range(1), 40, tol=1e-6)
    assert res["steps"] == 40
    assert res["violations"] == 0, res


def test_the_same_attack_violates_without_robust():
    """The attack above is real: today's filter crosses a barrier in that current."""
    env = SafetyFilter(mk(current=tuple(DIAGONAL)))
    res = attack(env, "toward_nearest", range(2), 60, tol=1e-3)
    assert res["violations"] > 0


def test_start_outside_the_certified_set_is_resampled():
    raw = mk(current=tuple(DIAGONAL)).unwrapped
    raw.reset(seed=3)
    # an obstacle 3 mm outside the env's own reset margin from the end effector (1 cm
    # is certified: the configuration-holding backup's tube at rest is below 1 cm)
    p_e = raw.context.ee_position
    radius = 0.2
    dist = radius + raw.obstacle_margin + raw.reset_margin + 0.003
    options = {"obstacles": [(p_e + dist * np.array([1.0, 0.0, 0.0]), radius)]}
    raw.reset(seed=3, options=options)
    start = raw.state
    filt = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
    filt.reset(seed=3, options=options)
    base = filt.unwrapped
    assert not np.array_equal(base.state, start)  # resampled
    assert filt._robust.certify_start(base.feedback_state, base.last_input).ok
    # that start itself is refused: with a fixed state there is nothing to resample
    with pytest.raises(ConfigurationError, match="no start certified"):
        filt.reset(seed=3, options={**options, "state": start})


def test_hold_input_viability_against_the_thruster_limit():
    env = mk().unwrapped
    env.reset(seed=0)
    plant = env.plant_spec
    x = env.state.copy()
    x[15:] = 0.0
    u_slow, ok_slow = hold_input(plant.with_current((0.2, 0.0, 0.0)), x)
    assert ok_slow and np.max(np.abs(u_slow)) <= plant.u_max
    _, ok_fast = hold_input(plant.with_current((0.0, 0.0, 0.8)), x)
    assert not ok_fast  # 0.8 m/s vertical: more drag than 50 N per thruster can cancel


def _viability_flags(current, steps):
    # the start is certified for the stated bounds (0.3 m/s), then the estimate sees
    # the real current
    filt = SafetyFilter(mk(current=current), robust=True)
    filt.reset(seed=0)
    flags = [
        filt.step(np.zeros(15, dtype=np.float32))[-1]["safety"]["viable"] for _ in range(steps)
    ]
    return flags, filt.episode_summary()


def test_viability_flag_fires_in_a_current_the_thrusters_cannot_hold():
    flags, summary = _viability_flags((0.0, 0.0, 0.8), 60)
    assert flags[0]  # before the estimate has seen the current
    assert flags.count(False) > 0 and summary["non_viable_steps"] == flags.count(False)
    flags, summary = _viability_flags((0.2, 0.0, 0.0), 30)
    assert all(flags) and summary["non_viable_steps"] == 0


def test_station_input_holds_station_in_the_current():
    """At rest in the model's current, the station-keeping backup keeps it at rest."""
    env = mk().unwrapped
    env.reset(seed=1)
    plant = env.plant_spec.with_current((0.25, -0.1, 0.0))
    x = env.state.copy()
    x[15:] = 0.0
    u_hold, *_ = station_input(x, plant.params, 8.0, np.zeros(15), 1e9, plant.u_max)
    held = predict(x, u_hold, plant.kernel_args())
    drift = predict(x, np.zeros(15), plant.kernel_args())
    assert np.max(np.abs(held[15:])) < 1e-2 * np.max(np.abs(drift[15:]))


def test_error_tube_is_the_integral_of_its_differential_inequality():
    rng = np.random.default_rng(0)
    nd, dt, steps, k = 4, 0.1, 12, 8.0
    e_q0, e_z0, a_first, a_c, a_d, a_r = (rng.uniform(0, 1, nd) for _ in range(6))
    tube = error_tube(dt, steps, k, e_q0, e_z0, a_first, a_c, a_d, a_r)
    h = 1e-5
    eq, ez, t = e_q0.copy(), e_z0.copy(), 0.0
    ref = []
    for s in range(steps):
        for _ in range(int(round(dt / h))):
            if s == 0:
                dz = a_first
            else:
                tau = t - dt
                dz = -k * ez + a_c + a_d * np.exp(-k * tau) + a_r * (dt + tau)
            eq = eq + h * ez
            ez = ez + h * dz
            t += h
        ref.append(eq.copy())
    np.testing.assert_allclose(tube, np.array(ref), rtol=2e-3, atol=1e-7)


def test_robust_false_is_todays_filter_bit_for_bit():
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (30, 15)).astype(np.float32)
    runs = []
    for kw in ({}, {"robust": False}):
        filt = SafetyFilter(mk(), **kw)
        filt.reset(seed=4)
        runs.append(np.array([filt.step(a)[-1]["applied_input"] for a in actions]))
    assert runs[0].tobytes() == runs[1].tobytes()


def test_bad_robust_argument_raises():
    with pytest.raises(ConfigurationError):
        SafetyFilter(mk(), robust="yes")
    with pytest.raises(ConfigurationError):
        RobustSpec(mismatch=1.5)


def _reference(env):
    """Switch a robust filter to the NumPy reference (margins and estimator)."""
    env._robust.compiled = False
    env._robust.observer.compiled = False
    return env


@pytest.mark.parametrize("current", [None, tuple(DIAGONAL)], ids=["still", "current"])
def test_compiled_filter_decides_as_the_numpy_reference(current):
    """Seeded A/B: the same candidate every step, applied inputs equal to 1e-9 N.

    The compiled estimator and tube sum in another order than NumPy (rounding only);
    in still water the applied inputs are equal bit for bit.
    """
    kw = {} if current is None else {"current": current}
    runs = []
    for env in (
        SafetyFilter(mk(**kw), robust=True),
        _reference(SafetyFilter(mk(**kw), robust=True)),
    ):
        env.reset(seed=1)
        rng = np.random.default_rng(1)
        out = []
        for _ in range(40):
            *_, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
            out.append(info["safety"])
        runs.append(out)
    for a, b in zip(*runs, strict=True):
        assert a["candidate"] == b["candidate"]
        assert a["certified"] == b["certified"]
        np.testing.assert_allclose(a["applied_input"], b["applied_input"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a["current_estimate"], b["current_estimate"], atol=1e-11)
        if current is None:
            assert np.array_equal(a["applied_input"], b["applied_input"])
    assert {a["source"] for a in runs[0]} != {"nominal"}  # the ladder was exercised


def test_compiled_margins_match_the_numpy_reference():
    """The tube's state terms and per-period rows of the kernels against the NumPy code."""
    env = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
    env.reset(seed=2)
    robust = env._robust
    rng = np.random.default_rng(2)
    for _ in range(6):  # a few steps, so the estimate and its bound move
        env.step(rng.uniform(-1, 1, 15).astype(np.float32))
    x = env.unwrapped.feedback_state
    fast = robust._state_terms(x)
    ref = robust._state_terms_reference(x)
    for key in ("minv_b", "hold_signed", "lipschitz", "current_rows"):
        np.testing.assert_allclose(fast[key], ref[key], rtol=1e-9, atol=1e-12, err_msg=key)
    assert fast["noise_obstacle"] == pytest.approx(ref["noise_obstacle"], rel=1e-12, abs=1e-15)
    from aiauv_gym.wrappers.robust import _tube_rows

    steps, nb = robust.max_steps, robust.margins.shape[0]
    hold_q = x[:15] + rng.uniform(-0.02, 0.02, 15)  # a held point the plant drifted from
    for u, hold in ((np.zeros(15), None), (rng.uniform(-5, 5, 15), None), (np.zeros(15), hold_q)):
        rows, terminal = np.empty((steps, nb)), np.empty((steps, nb))
        e1 = robust._hold_start(x, u, hold, fast)
        assert np.any(e1 > 0) == (hold is not None)
        _tube_rows(
            x[15:], u, fast["minv_b"], fast["hold_signed"], fast["lipschitz"],
            fast["current_rows"], fast["noise_obstacle"], robust._profiles(),
            *robust._noise, e1, robust._tube_settings(), robust.margins, rows, terminal,
        )  # fmt: skip
        want = robust.margins[None, :] + robust.tube(x, u, ref, hold)
        np.testing.assert_allclose(rows, want[:steps], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(terminal, want[steps:], rtol=1e-9, atol=1e-12)


def test_estimator_takes_the_certificates_prediction_bit_for_bit():
    """Handing the applied certificate's first period to the estimator changes nothing."""
    runs = []
    for share in (True, False):
        env = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
        robust, given = env._robust, []
        inner = robust.observe

        def observe(x, u, x_next, predicted=None, cert=True, inner=inner, share=share, given=given):
            given.append(predicted is not None)
            inner(x, u, x_next, predicted if share else None, cert)

        robust.observe = observe
        env.reset(seed=3)
        rng = np.random.default_rng(3)
        out = []
        for _ in range(25):
            *_, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
            out.append((info["safety"]["applied_input"], info["safety"]["current_estimate"]))
        runs.append((out, given))
    assert sum(runs[0][1]) >= 20  # handed over on (almost) every step
    for (ua, va), (ub, vb) in zip(runs[0][0], runs[1][0], strict=True):
        assert np.array_equal(ua, ub) and np.array_equal(va, vb)


def test_kernel_holding_input_is_the_least_squares_one():
    """The kernel's B^T (B B^T)^-1 n(x, 0) is NumPy's least-norm solution (viability)."""
    env = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
    env.reset(seed=4)
    robust = env._robust
    robust._set_current(np.array([0.2, -0.25, 0.1]), 0.1)
    x = env.unwrapped.feedback_state
    b, bias0, u_hold = robust._state_terms(x)["hold"]
    want, _ = hold_input(robust.plant, x)
    np.testing.assert_allclose(u_hold, want, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b @ u_hold, bias0, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------- the configuration hold
def _rotation(q):
    """World-from-body rotation of a scalar-first unit quaternion (SciPy: scalar last)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()


def test_hold_error_is_the_configuration_error_in_zetas_coordinates():
    env = mk().unwrapped
    env.reset(seed=2)
    x = env.state.copy()
    hold_q = x[:15].copy()
    e = np.empty(14)
    hold_error(x, hold_q, e)
    assert np.all(e == 0.0)
    rng = np.random.default_rng(0)
    y = x.copy()
    d, dtheta = rng.normal(0, 0.1, 3), rng.normal(0, 0.05, 8)
    phi = rng.normal(0, 0.2, 3)  # a body-frame rotation vector
    half = 0.5 * np.linalg.norm(phi)
    dq = np.concatenate([[np.cos(half)], np.sin(half) * phi / np.linalg.norm(phi)])
    from aiauv_gym.model.rotations import quat_multiply

    y[:3] += d
    y[3:7] = quat_multiply(x[3:7], dq)
    y[7:15] += dtheta
    hold_error(y, hold_q, e)
    np.testing.assert_allclose(e[:3], _rotation(y[3:7]).T @ d, atol=1e-12)
    # 2 sgn(eta) eps of the relative quaternion: 2 sin(|phi|/2) along phi
    np.testing.assert_allclose(e[3:6], 2 * np.sin(half) * phi / np.linalg.norm(phi), atol=1e-12)
    np.testing.assert_allclose(e[6:], dtheta, atol=1e-15)
    # along the motion e_dot = zeta at e = 0 (finite difference over 1 ms of the model)
    z = x.copy()
    z[15:] = rng.normal(0, 0.2, 14)
    plant = env.plant_spec
    z1 = predict(z, np.zeros(15), (1e-3, 1, plant.method, plant.params, 1e9, 1e9))
    hold_error(z1, z[:15], e)
    zeta_mid = 0.5 * (z[15:] + z1[15:])
    np.testing.assert_allclose(e / 1e-3, zeta_mid, rtol=0, atol=5e-4)


@pytest.mark.parametrize("gain", [8.0, 16.0])
def test_hold_tube_bounds_every_forcing_inside_it(gain):
    """Signed forcings and initial errors inside the bounds stay inside the tube.

    The error under the sampled backup (its correction computed at each period start
    and held), integrated finely; K = 16 is where the sampled loop oscillates.
    """
    rng = np.random.default_rng(3)
    nd, dt, steps = 3, 0.1, 25
    kp = gain * gain / 4
    bounds = [rng.uniform(0, 1, nd) for _ in range(7)]
    tube = hold_error_tube(dt, steps, gain, *bounds)
    assert np.all(np.diff(tube, axis=0) >= 0)
    shapes = hold_decay_shapes(dt, steps, gain)
    e_q0, e_z0, a_f, a_c, a_z, a_r, a_e = bounds
    sub = 400
    h = dt / sub
    for trial in range(4):
        signs = rng.choice([-1.0, 1.0], (6, nd)) if trial else np.ones((6, nd))
        freq = rng.uniform(0, 8, (5, nd)) if trial else np.zeros((5, nd))
        eq, ez = signs[0] * e_q0, signs[1] * e_z0
        worst = np.abs(eq)
        for s in range(steps):
            c = np.zeros(nd) if s == 0 else -kp * eq - gain * ez
            for i in range(sub):
                t = s * dt + (i + 0.5) * h
                if s == 0:
                    a = signs[2] * a_f * np.cos(freq[0] * t)
                else:
                    tau = t - dt
                    a = (
                        signs[3] * a_c * np.cos(freq[1] * tau)
                        + signs[4] * a_z * shapes[0, s] * np.cos(freq[2] * tau)
                        + a_r * (dt + tau) * np.cos(freq[3] * tau)
                        + signs[5] * a_e * shapes[1, s] * np.cos(freq[4] * tau)
                    )
                acc = c + a
                eq, ez = eq + h * ez + 0.5 * h * h * acc, ez + h * acc
                worst = np.maximum(worst, np.abs(eq))
            assert np.all(worst <= tube[s] * (1 + 2e-3) + 1e-9), (trial, s)
    # the decay shapes are the model's own acceleration under the sampled backup
    e, z = 0.0, 1.0
    for s in range(1, 6):
        c = -kp * e - gain * z
        assert abs(c) == pytest.approx(shapes[0, s])
        e, z = e + dt * z + 0.5 * dt * dt * c, z + dt * c


def test_hold_backup_settles_where_the_velocity_only_backup_creeps():
    """The mechanism of docs/safety.md "Full episodes": a persistent unmodelled force.

    The backup's model is nominal in the true current; the plant has -15 % masses and
    +15 % damping and thrust. Under the velocity-only station keeping the plant creeps
    away from where it started; holding the configuration it settles nearby.
    """
    current = (0.25 * np.cos(np.pi / 4), 0.25 * np.sin(np.pi / 4), 0.0)
    plant_params = VehicleParams.eelume().perturbed(
        mass=0.85, added_mass=0.85, damping=1.15, thruster_gains=1.15
    )
    env = mk(current=current, plant_params=plant_params).unwrapped
    env.reset(seed=1)
    model = env.plant_spec.with_current(current)  # nominal, told the true current
    truth = env.plant  # the mismatched plant
    from aiauv_gym.control.plant import PlantSpec

    true_args = PlantSpec.of(truth, env.dt, env.rate_limit, env.sigma_min).kernel_args()
    drift = {}
    for hold in (True, False):
        x = env.state.copy()
        x[15:] = 0.0
        x0, u, e = x.copy(), np.zeros(15), np.empty(14)
        history = []
        for _ in range(100):  # 10 s
            if hold:
                u, *_ = hold_backup_input(x, model.params, 8.0, 16.0, x0[:15], u, 100.0, 50.0)
            else:
                u, *_ = station_input(x, model.params, 8.0, u, 100.0, 50.0)
            x = predict(x, u, true_args)
            hold_error(x, x0[:15], e)
            history.append(np.abs(e).max())
        drift[hold] = np.array(history)
    assert drift[False][-1] > 5 * drift[True][-1]
    assert drift[True][-1] <= 1.02 * drift[True][-20]  # settled: not growing
    assert drift[False][-1] > 1.15 * drift[False][-20]  # still creeping (linearly: 10/8)


def test_hold_point_stays_while_the_backup_is_applied():
    """Kept while the backup toward it is applied; dropped by any other input."""
    filt = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
    filt.reset(seed=0)
    robust, base = filt._robust, filt.unwrapped
    x0, u_prev = base.feedback_state.copy(), base.last_input.copy()
    x0[15:] = np.random.default_rng(0).normal(0, 0.05, 14)  # moving: the hold pulls back
    u = robust.brake(x0, u_prev)
    x1 = predict(x0, u, robust._plant_args)
    robust.observe(x0, u, x1)
    np.testing.assert_array_equal(robust.hold_point, x0[:15])
    u1 = robust.brake(x1, u)  # toward x0's configuration, not x1's
    u_fresh, *_ = station_input(x1, robust._pk, robust.brake_rate, u, robust._du_max, 50.0)
    assert not np.allclose(u1, u_fresh)
    x2 = predict(x1, u1, robust._plant_args)
    robust.observe(x1, u1, x2)
    np.testing.assert_array_equal(robust.hold_point, x0[:15])
    robust.brake(x2, u1)
    robust.observe(
        x2, np.zeros(15), predict(x2, np.zeros(15), robust._plant_args)
    )  # not the backup
    assert robust.hold_point is None
    # RobustSpec(hold_configuration=False): the velocity-only backup, no hold point
    flat = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=RobustSpec(hold_configuration=False))
    flat.reset(seed=0)
    assert flat._robust.hold_gain == 0.0 and flat._robust.hold_point is None


def test_alternative_is_the_backup_from_a_fresh_hold_point():
    filt = SafetyFilter(mk(current=tuple(DIAGONAL)), robust=True)
    filt.reset(seed=0)
    robust, base = filt._robust, filt.unwrapped
    x0, u_prev = base.feedback_state.copy(), base.last_input.copy()
    assert robust.alternative(x0, u_prev) is None  # no hold point kept yet
    x0[15:] = np.random.default_rng(0).normal(0, 0.05, 14)
    u = robust.brake(x0, u_prev)
    x1 = predict(x0, u, robust._plant_args)
    robust.observe(x0, u, x1)  # the hold point is x0's configuration
    kept = robust.brake(x1, u)
    alt = robust.alternative(x1, u)
    fresh, *_ = hold_backup_input(
        x1, robust._pk, robust.brake_rate, robust.hold_gain, x1[:15].copy(), u,
        robust._du_max, robust._u_max,
    )  # fmt: skip
    np.testing.assert_array_equal(alt, fresh)
    assert not np.allclose(alt, kept)
    # applied, the fresh backup makes x1's configuration the hold point
    robust.observe(x1, alt, predict(x1, alt, robust._plant_args))
    np.testing.assert_array_equal(robust.hold_point, x1[:15])


def _near_start_episode(env_id: str, adversary: str, seed: int, alternative: bool) -> dict:
    """A falsifier episode (obstacle near the start, 0.25 m/s at 45 deg), 40 steps."""
    from aiauv_gym.wrappers.falsifier import _near_start_obstacle, make_policy

    c = 0.25 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    filt = SafetyFilter(mk(current=tuple(c)), mode="single", robust=True)
    if not alternative:
        filt._robust.alternative = lambda x, u_prev: None
    policy, rng = make_policy(adversary), np.random.default_rng(10_000 + seed)
    filt.reset(seed=seed)
    filt.reset(seed=seed, options={"obstacles": _near_start_obstacle(filt, rng)})
    lowest, uncertified = np.inf, []
    for k in range(40):
        *_, term, trunc, info = filt.step(policy(filt, rng, k).astype(np.float32))
        lowest = min(lowest, info["min_barrier"])
        if not info["safety"]["certified"]:
            uncertified.append(k)
        if term or trunc:
            break
    return {"min_barrier": lowest, "uncertified": uncertified}


def test_fresh_hold_point_keeps_the_falsifiers_joint_limit_episode_certified():
    """The episode that crossed joint 5's limit (-0.037 rad) after step 19's certificate.

    At step 20 the backup toward the kept hold point misses its margins by 1.3 mm;
    in 0.4.0 it was then applied uncertified, the clipped backup dropped its hold
    point and the velocity-only backup let the joint creep past its limit. The
    backup from a fresh hold point is certified there.
    """
    without = _near_start_episode(REACH, "uniform", 1, alternative=False)
    assert 20 in without["uncertified"]  # the kept hold point's backup alone: not certified
    with_it = _near_start_episode(REACH, "uniform", 1, alternative=True)
    assert with_it["min_barrier"] > 0.0 and 20 not in with_it["uncertified"], with_it


def test_comparing_with_a_fresh_hold_point_lets_an_overshooting_hold_go():
    """Why the comparison: a kept hold point alone, applied uncertified and clipped.

    StationKeeping, ``const_plus`` with the obstacle near the start (the episode that
    made 0.4.0 drop a clipped uncertified backup's hold point): held without the
    alternative, the PD overshoots under the input rate bound into a joint limit;
    compared with the fresh hold point's backup at every uncertified step, it is let
    go and no barrier is crossed.
    """
    sk = "aiauv_gym/AIAUVStationKeeping-v1"
    held = _near_start_episode(sk, "const_plus", 1, alternative=False)
    assert held["min_barrier"] < -0.1
    compared = _near_start_episode(sk, "const_plus", 1, alternative=True)
    assert compared["min_barrier"] > 0.0, compared


def test_no_alternatives_with_a_sensed_state():
    """With a sensor-noise bound the fresh hold point is not compared (0.4.0's hold rule)."""
    noisy = SafetyFilter(
        mk(observation_noise=DEFAULT_SENSOR_NOISE, feedback="estimated"), robust=True
    )
    noisy.reset(seed=0)
    robust, base = noisy._robust, noisy.unwrapped
    assert not robust.exact_feedback
    x, u_prev = base.feedback_state.copy(), base.last_input.copy()
    u = robust.brake(x, u_prev)
    robust.observe(x, u, predict(x, u, robust._plant_args), certified=True)
    assert robust.hold_point is not None and robust.alternative(x, u) is None
    # a clipped backup applied uncertified drops the hold point there
    robust.brake(x, u)
    robust._brake = (*robust._brake[:3], False)
    robust.observe(x, robust._brake[1], x, certified=False)
    assert robust.hold_point is None
    exact = SafetyFilter(mk(), robust=True)
    exact.reset(seed=0)
    assert exact._robust.exact_feedback
