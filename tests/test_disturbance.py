"""The online disturbance estimate (current and residual) and the reference controller using it."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import aiauv_gym  # noqa: F401
from aiauv_gym.control import ThesisGains
from aiauv_gym.control.context import build_context
from aiauv_gym.control.disturbance import DisturbanceObserver, disturbed_context
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model.current import GaussMarkovCurrent
from baselines import ReferencePolicy
from baselines.policies import (
    DISTURBANCE_GAINS,
    MISMATCH_OBSERVER,
    UNKNOWN_OCEAN,
    UNKNOWN_OCEAN_GAINS,
)

ENV = "aiauv_gym/AIAUVReach-v1"
CONVERGENCE_S = 2.0
"""Documented (docs/ocean.md): a constant 0.3 m/s current is estimated to within
0.02 m/s within this time of the episode start (measured: 0.8-0.9 s)."""


def _run(env_kwargs: dict, steps: int, seed: int = 0, **policy_kwargs):
    """Observer-mode reference controller; per step (true current, estimate, info)."""
    env = gym.make(ENV, action_mode="inputs", **env_kwargs)
    policy = ReferencePolicy(env, "hierarchical", disturbance="observer", **policy_kwargs)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        est = policy.estimate()
        out.append((env.unwrapped.current_velocity, est, info, policy))
        if term or trunc:
            break
    return out


def test_disturbed_context_is_build_context_without_residual():
    model = AIAUV()
    model.set_current([0.1, -0.2, 0.05])
    x = model.initial_state(
        theta=[0.4, -0.2, 0.3, 0.1, 0.5, 0, -0.3, 0.2], zeta=np.linspace(-0.1, 0.1, 14)
    )
    ref = build_context(model, x, 0.3)
    for res in (None, np.zeros(14)):
        ctx = disturbed_context(model, x, 0.3, res)
        for a, b in zip(ref.terms, ctx.terms, strict=True):
            assert np.array_equal(a, b)


def test_residual_enters_as_a_generalised_force():
    """M (zeta_dot' - zeta_dot) = tau_r for every input: the residual is a force on the rhs."""
    model = AIAUV()
    x = model.initial_state(theta=[0.4, -0.2, 0.3, 0.1, 0.5, 0, -0.3, 0.2])
    tau = np.random.default_rng(0).normal(size=14) * 10.0
    ref, ctx = build_context(model, x), disturbed_context(model, x, 0.0, tau)
    u = np.random.default_rng(1).uniform(-50, 50, 15)
    acc_ref = ref.terms.zeta_drift + ref.terms.zeta_input @ u
    acc = ctx.terms.zeta_drift + ctx.terms.zeta_input @ u
    np.testing.assert_allclose(ctx.terms.M @ (acc - acc_ref), tau, atol=1e-9)
    np.testing.assert_allclose(ref.terms.bias - ctx.terms.bias, tau, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [{"dt": 0.0}, {"current_rate": -1.0}, {"force_noise": 0.0}, {"max_current_step": math.nan}],
)
def test_observer_rejects_bad_settings(kwargs):
    args = {"dt": 0.1, **kwargs}
    with pytest.raises(ConfigurationError):
        DisturbanceObserver(AIAUV(), **args)


def test_residual_off_with_infinite_time_constant():
    model = AIAUV()
    plant = AIAUV(VehicleParams.eelume().perturbed(thruster_gains=0.7))
    obs = DisturbanceObserver(model, 0.1, residual_time_constant=math.inf)
    x = model.initial_state()
    u = np.full(15, 10.0)
    for _ in range(5):
        x_next = plant.step(x, u, 0.1)
        est = obs.update(x, u, x_next)
        x = x_next
    assert not np.any(est.residual)
    assert np.any(obs.last_innovation)


def test_observer_leaves_the_model_alone():
    model = AIAUV()
    obs = DisturbanceObserver(model, 0.1)
    x = model.initial_state()
    obs.update(x, np.ones(15), model.step(x, np.ones(15), 0.1))
    assert not np.any(model.current)


@pytest.mark.parametrize("psi", [0.0, 2.3, -1.9])
def test_constant_current_converges_within_documented_time_and_bound(psi):
    vc = 0.3 * np.array([math.cos(psi), math.sin(psi), 0.0])
    rows = _run({"current": vc}, 60)
    err = np.array([np.linalg.norm(e.current - v) for v, e, _, _ in rows])
    bound = np.array([e.current_bound for _, e, _, _ in rows])
    k = int(round(CONVERGENCE_S / 0.1))
    assert np.all(err[k:] <= 0.02), err
    assert np.all(err <= bound)
    assert bound[-1] < 0.25 * bound[0]  # the bound shrinks as the filter converges
    # a pure current leaves (almost) no residual: the current took the force
    assert np.max(np.abs(rows[-1][1].residual)) < 0.5


def test_gauss_markov_current_tracked_within_bound():
    current = GaussMarkovCurrent(mean_speed=0.25, mean_direction=1.0, direction_std=0.2)
    rows = _run({"current": current}, 80, seed=3)
    truth = np.array([v for v, *_ in rows])
    assert np.ptp(truth, axis=0).max() > 1e-3  # the current did move
    err = np.array([np.linalg.norm(e.current - v) for v, e, _, _ in rows])
    bound = np.array([e.current_bound for _, e, _, _ in rows])
    k = int(round(CONVERGENCE_S / 0.1))
    assert np.all(err[k:] <= 0.03)
    assert np.all(err <= bound)


@pytest.mark.parametrize("factor", [0.85, 1.15])
def test_damping_mismatch_in_a_current_force_matched(factor):
    """With +-15 % damping the estimate explains the plant's force: its innovation is a
    small part of what the nominal still-water model misses, within the force bound."""
    params = VehicleParams.eelume().perturbed(damping=factor)
    env_kwargs = {"current": (0.0, 0.25, 0.0), "plant_params": params}
    env = gym.make(ENV, action_mode="inputs", **env_kwargs)
    policy = ReferencePolicy(env, "hierarchical", disturbance="observer")
    nominal = AIAUV(max_substep=env.unwrapped.model.max_substep)
    obs, _ = env.reset(seed=1)
    raw, left, covered, prev = [], [], [], None
    for k in range(60):
        x = env.unwrapped.state.copy()
        obs, _, _, _, info = env.step(policy.predict(obs)[0])
        if k == 0:
            continue
        nc = nominal.n_config
        mass = nominal.mass_matrix(x[7:nc])
        d = mass @ (env.unwrapped.state[nc:] - nominal.step(x, info["applied_input"], 0.1)[nc:])
        raw.append(np.linalg.norm(d / 0.1))
        e = policy._slots[0]["observer"].last_innovation
        left.append(np.linalg.norm(e))
        if prev is not None and k > 30:
            covered.append(np.linalg.norm(e) <= np.linalg.norm(prev))
        prev = policy.estimate().force_bound
    raw, left = np.array(raw), np.array(left)
    assert np.median(left[30:]) < 0.25 * np.median(raw[30:])
    assert np.mean(covered) >= 0.9
    # the current estimate absorbs the damping error: it is off, but not by more
    # than the damping factor explains (|v_c| scales about as sqrt(factor))
    est = policy.estimate().current
    assert abs(np.linalg.norm(est) - 0.25) < 0.25 * abs(1 - math.sqrt(factor)) + 0.03


def test_reference_controller_reaches_target_in_a_current():
    """Fast subset: one short episode in 0.25 m/s, the recommended configuration."""
    vc = (0.0, -0.25, 0.0)
    rows = _run({"current": vc}, 300, seed=0, base_attitude=True)
    assert rows[-1][2]["is_success"]
    assert min(info["min_barrier"] for *_, info, _ in rows) >= 0.0


def test_rate_aware_rows_keep_the_joint_limits_in_a_current():
    """The episode whose joint 7 settles below its limit with the thesis's sampled rows
    (seed 1, 0.25 m/s at 45 deg: 18 violating steps, docs/ocean.md): with the rate-aware
    rows it reaches the target and no barrier goes below zero."""
    vc = 0.25 * np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
    rows = _run({"current": vc}, 600, seed=1, base_attitude=True, barrier_rows="rate_aware")
    assert len(rows) == 600 and rows[-1][2]["is_success"]
    assert min(info["min_barrier"] for *_, info, _ in rows) >= 0.0


def test_robust_rows_hold_the_joint_limits_under_mismatch():
    """Still water, +15 % mismatch (masses and added mass x1.15, damping and thrust
    x0.85), seed 1: the rate-aware rows with thrust gains estimated cross a barrier
    (160 steps, down to -1.0, docs/ocean.md); robust to a 20 % acceleration error the
    controller reaches the target with every barrier >= 0."""
    plant = VehicleParams.eelume().perturbed(
        mass=1.15, added_mass=1.15, damping=0.85, thruster_gains=0.85
    )
    kw = {"base_attitude": True, "barrier_rows": "rate_aware", "observer": MISMATCH_OBSERVER}
    rows = _run({"plant_params": plant}, 600, seed=1, row_uncertainty=0.2, **kw)
    assert rows[-1][2]["is_success"]
    assert min(info["min_barrier"] for *_, info, _ in rows) >= 0.0
    nominal = _run({"plant_params": plant}, 600, seed=1, **kw)
    assert min(info["min_barrier"] for *_, info, _ in nominal) < -0.1


def test_barrier_rows_carried_at_their_bounds_hold_the_base_in_a_current():
    """Seed 8, 0.25 m/s along x (docs/ocean.md, "The base drift"): with the barrier rows
    carried at their values the lower level cannot hold the base and it drifts with the
    water; carried at their bounds it stays within a few decimetres."""
    drift = {}
    for carry in ("value", "bound"):
        drift[carry] = _base_drift(
            {"current": (0.25, 0.0, 0.0)},
            8,
            200,
            disturbance="observer",
            base_attitude=True,
            barrier_rows="rate_aware",
            carry_barriers=carry,
        )
    assert drift["value"] > 1.0 and drift["bound"] < 0.5, drift
    env = gym.make(ENV, action_mode="inputs")
    with pytest.raises(ConfigurationError, match="carry_barriers"):
        ReferencePolicy(env, "hierarchical", carry_barriers="values")


def _base_drift(env_kwargs: dict, seed: int, steps: int, **policy_kwargs) -> float:
    """Largest distance [m] of the base from its start over ``steps`` reference steps."""
    env = gym.make(ENV, action_mode="inputs", **env_kwargs)
    policy = ReferencePolicy(env, "hierarchical", **policy_kwargs)
    obs, _ = env.reset(seed=seed)
    start = env.unwrapped.state[:3].copy()
    worst = 0.0
    for _ in range(steps):
        obs, *_ = env.step(policy.predict(obs)[0])
        worst = max(worst, float(np.linalg.norm(env.unwrapped.state[:3] - start)))
    return worst


@pytest.mark.slow
@pytest.mark.parametrize("f", [0.15, -0.15])
def test_robust_rows_under_mismatch_twenty_episodes(f):
    """20 seeded still-water episodes, +-15 % mismatch (docs/ocean.md: 20 of 20 each)."""
    plant = VehicleParams.eelume().perturbed(
        mass=1 + f, added_mass=1 + f, damping=1 - f, thruster_gains=1 - f
    )
    successes = violating = 0
    for seed in range(20):
        rows = _run(
            {"plant_params": plant},
            600,
            seed=seed,
            base_attitude=True,
            barrier_rows="rate_aware",
            observer=MISMATCH_OBSERVER,
            row_uncertainty=0.2,
        )
        successes += bool(rows[-1][2]["is_success"])
        violating += any(info["min_barrier"] < -1e-3 for *_, info, _ in rows)
    assert successes >= 16 and violating == 0


RECOMMENDED_OCEAN = {k: v for k, v in UNKNOWN_OCEAN.items() if k != "disturbance"}
"""docs/ocean.md, "The recommended configuration for an unknown ocean" (``_run`` sets
the disturbance mode)."""


def _mismatched_current(f: float, seed: int) -> dict:
    """Env kwargs: 0.25 m/s along 45 deg * (seed mod 8), masses x(1 + f), thrust and
    damping x(1 - f) (``benchmarks/ocean_reference.py``'s conditions)."""
    psi = math.radians(45.0 * (seed % 8))
    return {
        "current": 0.25 * np.array([math.cos(psi), math.sin(psi), 0.0]),
        "plant_params": VehicleParams.eelume().perturbed(
            mass=1 + f, added_mass=1 + f, damping=1 - f, thruster_gains=1 - f
        ),
    }


def test_unknown_ocean_gains_keep_the_joint_limit_under_minus_15_percent():
    """Seed 13 of the -15 % mismatch in 0.25 m/s (current at 225 deg): with the thesis's
    weights and the 0.01 tightening the base drifts and the robust rows' uncovered
    acceleration error (thrust and drag x1.35 of the model's) takes joint 7 below its
    limit near the end (docs/ocean.md); with UNKNOWN_OCEAN's gains (base tasks weighted
    60, tightening 0.03) no barrier goes below zero and the target is reached."""
    kw = _mismatched_current(-0.15, 13)
    old = _run(kw, 600, seed=13, **{**RECOMMENDED_OCEAN, "gains": DISTURBANCE_GAINS})
    assert min(info["min_barrier"] for *_, info, _ in old) < -0.005
    rows = _run(kw, 600, seed=13, **RECOMMENDED_OCEAN)
    assert min(info["min_barrier"] for *_, info, _ in rows) >= 0.0
    assert rows[-1][2]["is_success"]


def test_unknown_ocean_base_weight_holds_the_base_in_a_current():
    """Seed 33, 0.25 m/s at 45 deg, no mismatch (docs/ocean.md, "What the sixty episodes
    add"): with the base tasks' thesis weight 10 the lower level lets the base drift
    with the water (about 1 m in 25 s) while the end effector holds the target; with
    UNKNOWN_OCEAN's 60 it stays within 0.5 m."""
    psi = math.radians(45.0)
    vc = 0.25 * np.array([math.cos(psi), math.sin(psi), 0.0])
    drift = {}
    for name, gains in (("thesis", ThesisGains(tightening=0.03)), ("preset", UNKNOWN_OCEAN_GAINS)):
        drift[name] = _base_drift({"current": vc}, 33, 250, **{**UNKNOWN_OCEAN, "gains": gains})
    assert drift["thesis"] > 0.8 and drift["preset"] < 0.5, drift


@pytest.mark.slow
@pytest.mark.parametrize("f", [None, 0.15, -0.15])
def test_recommended_configuration_in_a_current_twenty_episodes(f):
    """0.25 m/s along 45 deg * (seed mod 8), alone and with +-15 % mismatch (docs/ocean.md:
    20 of 20 each, no violating step)."""
    successes = violating = 0
    for seed in range(20):
        kw = _mismatched_current(0.0 if f is None else f, seed)
        if f is None:
            del kw["plant_params"]
        rows = _run(kw, 600, seed=seed, **RECOMMENDED_OCEAN)
        successes += bool(rows[-1][2]["is_success"])
        violating += any(info["min_barrier"] < 0.0 for *_, info, _ in rows)
    assert successes >= 16 and violating == 0


@pytest.mark.slow
@pytest.mark.parametrize("barrier_rows", ["ecbf", "rate_aware"])
def test_reference_controller_in_current_twenty_episodes(barrier_rows):
    """20 seeded episodes, the current along 45 deg * (seed mod 8) at 0.25 m/s."""
    successes, violating = 0, 0
    for seed in range(20):
        psi = math.radians(45.0 * (seed % 8))
        vc = 0.25 * np.array([math.cos(psi), math.sin(psi), 0.0])
        rows = _run({"current": vc}, 600, seed=seed, base_attitude=True, barrier_rows=barrier_rows)
        successes += bool(rows[-1][2]["is_success"])
        violating += any(info["min_barrier"] < 0.0 for *_, info, _ in rows)
    assert successes >= 16
    # measured (docs/ocean.md): with the thesis's rows 1 of 20 settles 0.001 below a
    # joint limit for 16 steps; with the rate-aware rows none violates
    assert violating <= (2 if barrier_rows == "ecbf" else 0)


def _observer_pair(**kwargs):
    """The compiled observer and its NumPy reference on one mismatched, noisy plant run."""
    model = AIAUV()
    plant = AIAUV(VehicleParams.eelume().perturbed(damping=1.15, thruster_gains=0.9))
    plant.set_current([0.25, -0.12, 0.04])
    fast = DisturbanceObserver(model, 0.1, **kwargs)
    ref = DisturbanceObserver(model, 0.1, compiled=False, **kwargs)
    return model, plant, fast, ref


def test_compiled_update_matches_the_numpy_reference():
    """Same equations: estimates within 1e-9 m/s, innovations within 1e-6 N over 100 updates.

    (The kernel's linear algebra sums in another order than NumPy's BLAS calls; the
    innovation divides a momentum difference by dt, so its rounding is the largest.)
    """
    model, plant, fast, ref = _observer_pair(bound_window_s=1.0)
    rng = np.random.default_rng(4)
    x = model.initial_state(theta=[0.3, -0.2, 0.1, 0.0, 0.4, 0.0, -0.2, 0.1])
    worst_v = worst_e = worst_b = 0.0
    for _ in range(100):
        u = rng.uniform(-20.0, 20.0, 15)
        x_next = plant.step(x, u, 0.1)
        sensed = x_next + np.concatenate([np.zeros(15), rng.normal(0.0, 2e-3, 14)])
        a, b = fast.update(x, u, sensed), ref.update(x, u, sensed)
        worst_v = max(worst_v, float(np.max(np.abs(a.current - b.current))))
        worst_b = max(worst_b, abs(a.current_bound - b.current_bound))
        worst_e = max(worst_e, float(np.max(np.abs(fast.last_innovation - ref.last_innovation))))
        np.testing.assert_allclose(a.residual, b.residual, rtol=0, atol=1e-7)
        np.testing.assert_allclose(a.force_bound, b.force_bound, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(a.current_covariance, b.current_covariance, rtol=0, atol=1e-12)
        x = sensed
    assert np.linalg.norm(a.current) > 0.1  # it did converge towards the current
    assert worst_v < 1e-9 and worst_b < 1e-9 and worst_e < 1e-6, (worst_v, worst_b, worst_e)


@pytest.mark.parametrize("compiled", [True, False])
def test_given_prediction_is_the_observers_own(compiled):
    """``predicted`` = the model's own step at the estimate: the same update, bit for bit."""
    model, plant, _, _ = _observer_pair()
    a = DisturbanceObserver(model, 0.1, compiled=compiled)
    b = DisturbanceObserver(model, 0.1, compiled=compiled)
    own = AIAUV(model.params)
    x = model.initial_state()
    u = np.full(15, 5.0)
    for _ in range(10):
        x_next = plant.step(x, u, 0.1)
        own.set_current(a.estimate.current)
        ea = a.update(x, u, x_next, predicted=own.step(x, u, 0.1))
        eb = b.update(x, u, x_next)
        assert np.array_equal(ea.current, eb.current)
        assert np.array_equal(a.last_innovation, b.last_innovation)
        assert ea.current_bound == eb.current_bound
        x = x_next


# ---------------------------------------------------------------- model mismatch
def _state(model: AIAUV) -> np.ndarray:
    return model.initial_state(
        theta=[0.4, -0.2, 0.3, 0.1, 0.5, 0, -0.3, 0.2], zeta=np.linspace(-0.1, 0.1, 14)
    )


def test_unit_gains_and_factor_leave_the_context_bit_for_bit():
    model = AIAUV()
    x = _state(model)
    ref = build_context(model, x)
    ctx = disturbed_context(model, x, 0.0, None, np.ones(15), 1.0)
    for a, b in zip(ref.terms, ctx.terms, strict=True):
        assert np.array_equal(a, b)


def test_input_gains_and_inertia_factor_give_the_perturbed_plants_input_map():
    """B diag(g) is the plant's B for thrust gains g; factor * M its M for mass x f."""
    model = AIAUV()
    x = _state(model)
    gains = np.r_[np.full(7, 0.85), np.ones(8)]
    plant = AIAUV(VehicleParams.eelume().perturbed(thruster_gains=0.85))
    ctx, ref = disturbed_context(model, x, 0.0, None, gains), build_context(plant, x)
    np.testing.assert_allclose(ctx.terms.B, ref.terms.B, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctx.terms.zeta_input, ref.terms.zeta_input, atol=1e-12)
    heavy = AIAUV(VehicleParams.eelume().perturbed(mass=1.15, added_mass=1.15))
    ctx, ref = disturbed_context(model, x, 0.0, None, None, 1.15), build_context(heavy, x)
    # not exact (the added mass of a link is not all proportional to C_a): 0.15 % of M
    # left, against 13 % without the factor
    err = np.linalg.norm(ctx.terms.M - ref.terms.M) / np.linalg.norm(ref.terms.M)
    assert err < 0.01
    np.testing.assert_allclose(ctx.terms.M @ ctx.terms.zeta_input, ctx.terms.B, atol=1e-9)
    with pytest.raises(ConfigurationError):
        disturbed_context(model, x, 0.0, None, None, -1.0)


@pytest.mark.parametrize(
    "kwargs", [{"input_gains": "bogus"}, {"gain_std": 0.0}, {"gain_limits": (1.2, 2.0)}]
)
def test_observer_rejects_bad_gain_settings(kwargs):
    with pytest.raises(ConfigurationError):
        DisturbanceObserver(AIAUV(), 0.1, **kwargs)


def _mismatch_run(factors: dict, steps: int, observer: dict | None, seed: int = 1):
    plant = VehicleParams.eelume().perturbed(**factors)
    return _run({"plant_params": plant}, steps, seed=seed, observer=observer)


def test_thrust_gains_identified_and_not_confused_with_damping():
    """Still water, a short closed-loop episode: thrust x0.85 gives gains near 0.85;
    damping x0.85 (a force that follows the motion, not the thrust) leaves them near 1."""
    rows = _mismatch_run({"thruster_gains": 0.85}, 100, MISMATCH_OBSERVER)
    g = rows[-1][1].input_gains
    np.testing.assert_array_equal(g[7:], 1.0)  # joints not estimated
    assert abs(np.mean(g[:7]) - 0.85) < 0.03  # measured 0.860
    assert np.max(np.abs(g[:7] - 0.85)) < 0.07  # measured 0.045
    rows = _mismatch_run({"damping": 0.85}, 100, MISMATCH_OBSERVER)
    assert np.max(np.abs(rows[-1][1].input_gains - 1.0)) < 0.06  # measured 0.03


def test_gains_shrink_the_innovation_under_thrust_mismatch():
    """The force the model misses per period: with the gains a fraction of the default's."""
    plant = VehicleParams.eelume().perturbed(thruster_gains=0.85)
    rms = {}
    for name, options in (("default", None), ("gains", MISMATCH_OBSERVER)):
        env = gym.make(ENV, action_mode="inputs", plant_params=plant)
        policy = ReferencePolicy(env, "hierarchical", disturbance="observer", observer=options)
        obs, _ = env.reset(seed=1)
        inn = []
        for _ in range(100):
            obs, *_ = env.step(policy.predict(obs)[0])
            inn.append(np.linalg.norm(policy._slots[0]["observer"].last_innovation))
        rms[name] = float(np.sqrt(np.mean(np.square(inn[20:]))))
    assert rms["gains"] < 0.5 * rms["default"]


@pytest.mark.slow
def test_mismatch_observer_in_still_water_eight_episodes():
    """docs/ocean.md, "under model mismatch": -15 % 8 of 8 without a violating step,
    +15 % 5 of 8 (the default observer: 2 of 8 and 0 of 8)."""
    results = {}
    for f in (-0.15, 0.15):
        plant = VehicleParams.eelume().perturbed(
            mass=1 + f, added_mass=1 + f, damping=1 - f, thruster_gains=1 - f
        )
        successes, violating = 0, 0
        for seed in range(8):
            rows = _run({"plant_params": plant}, 600, seed=seed, observer=MISMATCH_OBSERVER)
            successes += bool(rows[-1][2]["is_success"])
            violating += any(info["min_barrier"] < 0.0 for *_, info, _ in rows)
        results[f] = (successes, violating)
    assert results[-0.15][0] >= 7 and results[-0.15][1] <= 1
    assert results[0.15][0] >= 4
