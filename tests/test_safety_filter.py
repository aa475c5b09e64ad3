import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import SyncVectorEnv
from gymnasium.wrappers import RescaleAction, TransformAction
from stable_baselines3.common.vec_env import DummyVecEnv

from aiauv_gym.errors import ConfigurationError, NonFiniteError
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.falsifier import attack

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"
STATION = "aiauv_gym/AIAUVStationKeeping-v1"
IDS = (REACH, STATION)
MODES = ("single", "hierarchical")
TOL = -1e-6


def mk(env_id=REACH, **kw):
    """The env in inputs mode: the adversaries act on thruster forces and joint torques."""
    return gym.make(env_id, action_mode=kw.pop("action_mode", "inputs"), **kw)


def make(mode="single", env_id=REACH, **kw):
    return SafetyFilter(mk(env_id), mode=mode, **kw)


# ------------------------------------------------------------------ safety
@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    "adversary", ["bang_bang", "alternating", "toward_nearest", "pump", "const_minus"]
)
def test_falsifier_subset_finds_no_violation(env_id, mode, adversary):
    env = make(mode, env_id)
    res = attack(env, adversary, seeds=[3], steps=25, obstacle_near_start=adversary == "pump")
    assert res["violations"] == 0, res  # over every model substep
    assert min(res["min_barrier"].values()) >= TOL
    assert res["uncertified"] == 0, res  # a certified candidate (or recovery) always exists
    if env_id == REACH:  # exact model, no margins to recover
        assert res["rung_counts"].get("recovery", 0) == 0, res


@pytest.mark.parametrize("mode", MODES)
def test_the_attacks_are_real_without_the_filter(mode):
    # the same adversaries cross barriers on the unfiltered env within a few steps
    res = attack(mk(REACH), "toward_nearest", seeds=[3], steps=25)
    assert res["violations"] > 0


def test_hierarchical_reproducer_of_the_review_stays_safe():
    env = make("hierarchical")
    env.reset(seed=4)
    for k in range(7):
        *_, info = env.step(np.full(15, (-1.0) ** k, np.float32))
        assert info["min_barrier"] >= TOL and info["safety"]["certified"]


def test_certificate_predicts_the_env_bit_for_bit():
    env = make()
    env.reset(seed=0)
    base, rng = env.unwrapped, np.random.default_rng(0)
    for _ in range(15):
        x = base.state
        *_, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        u = info["safety"]["applied_input"]
        predicted = env.certifier.predict(x, u)
        assert np.array_equal(predicted, base.state)
        # the env's own integrator (a fresh call: no prediction handed over)
        assert np.array_equal(base.model.step(x, u, base.dt), predicted)
        assert np.array_equal(info["applied_input"], u)


def test_handing_the_certified_period_to_the_env_changes_nothing(monkeypatch):
    # the env reuses the certificate's first period instead of integrating it again:
    # the closed loop must be the one where it integrates, bit for bit
    import aiauv_gym.model.vehicle as vehicle

    integrate = vehicle.integ.integrate

    def run(share: bool):
        env = make()
        if not share:
            monkeypatch.setattr(env.certifier, "share_prediction", lambda *a: False)
        env.reset(seed=5)
        calls = []
        monkeypatch.setattr(vehicle.integ, "integrate", lambda *a: calls.append(1) or integrate(*a))
        rng, states = np.random.default_rng(5), []
        for _ in range(80):
            env.step(rng.uniform(-1, 1, 15).astype(np.float32))
            states.append(env.unwrapped.state)
        monkeypatch.setattr(vehicle.integ, "integrate", integrate)
        return np.array(states), len(calls)

    shared, integrated = run(True)
    plain, integrated_plain = run(False)
    assert np.array_equal(shared, plain)
    assert integrated_plain == 80 and integrated < 8  # the env integrated rarely


def test_remember_step_is_used_only_for_its_own_arguments():
    from aiauv_gym.model import AIAUV

    model = AIAUV(max_substep=0.025)
    x = model.initial_state()
    x[model.n_config] = 0.2  # surge
    u = np.linspace(-5, 5, model.n_inputs)
    truth = model.step(x, u, 0.1)
    fake = truth + 1.0  # not the model's answer: shows whether the memo was used
    model.remember_step(x, u, 0.1, fake)
    assert np.array_equal(model.step(x, u, 0.1), fake)
    assert np.array_equal(model.step(x, u, 0.1), truth)  # one entry, used once
    for args in ((x, u + 1e-12, 0.1), (x * (1 + 1e-12), u, 0.1), (x, u, 0.05)):
        model.remember_step(x, u, 0.1, fake)
        assert not np.array_equal(model.step(*args), fake)
    model.remember_step(x, u, 0.1, fake)
    model.set_current([0.1, 0.0, 0.0])  # the model changed: the entry is void
    assert not np.array_equal(model.step(x, u, 0.1), fake)


def test_brake_continuation_is_the_fresh_rollout_bit_for_bit():
    # the brake rung reuses the tail of the plan certified one step earlier: it must be
    # exactly what rolling the brake out again gives (ok, steps, margin, plan)
    env = make()
    env.reset(seed=3)
    base, cert, rng = env.unwrapped, env.certifier, np.random.default_rng(3)
    reused = 0
    for _ in range(60):
        x, u_prev = base.state, base.last_input
        cont = cert.continuation(x, u_prev)
        if cont is not None:
            fresh = copy.deepcopy(cert).certify(x, cert.brake(x, u_prev))
            assert fresh.ok and cont.steps == fresh.steps
            assert cont.min_barrier == fresh.min_barrier and cont.reason == fresh.reason
            assert np.array_equal(cont.plan, fresh.plan)
            assert np.array_equal(cont.period_margins, fresh.period_margins)
            assert np.array_equal(cont.states, fresh.states)
            assert np.array_equal(cont.next_state, fresh.next_state)
            reused += 1
        *_, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        assert info["safety"]["certified"]
    assert reused >= 10


def test_brake_continuation_needs_the_predicted_state_bit_for_bit():
    env = make()
    env.reset(seed=1)
    base, cert, rng = env.unwrapped, env.certifier, np.random.default_rng(1)
    for _ in range(30):  # until the applied input's certificate outlasts its own period
        *_, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        if info["safety"]["certificate_steps"] >= 3:
            break
    x, u = base.state, cert.brake(base.state, base.last_input)
    result = cert.certify(x, u)
    assert result.ok and result.steps >= 2
    x1 = result.next_state
    assert np.array_equal(x1, cert.predict(x, u))
    assert cert.continuation(x1, u) is not None
    nudged = x1.copy()
    nudged[0] = np.nextafter(nudged[0], np.inf)  # one ulp (a kick, noise, mismatch)
    assert cert.continuation(nudged, u) is None
    u_nudged = u.copy()
    u_nudged[0] = np.nextafter(u_nudged[0], np.inf)
    assert cert.continuation(x1, u_nudged) is None
    assert cert.continuation(x1, u, cert.margins + 1e-3) is None
    cert.set_obstacles(base.obstacles, base.obstacle_margin)  # obstacles (re)installed
    assert cert.continuation(x1, u) is None


def test_index_gradient_of_the_tail_bound_is_the_actuation_index_gradient():
    from aiauv_gym.model.actuation import actuation_index
    from aiauv_gym.wrappers.certificate import index_gradient

    model = mk().unwrapped.model
    rng = np.random.default_rng(0)
    for theta in [rng.uniform(-1, 1, 8) for _ in range(5)] + [np.zeros(8)]:
        ref = actuation_index(model, theta).gradient
        got = index_gradient(model._pk, theta)
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(ref).max()))


def test_compiled_rate_aware_rows_are_the_python_rows():
    # the projection's rows come from one compiled kernel: they must be the generic
    # RateAwareECBF.rows (Python, a second build_context along the flow) on random
    # states, joint angles, velocities, held inputs and obstacles
    from aiauv_gym.control.barriers import JointLimitBarriers
    from aiauv_gym.control.context import build_context

    env = make()
    env.reset(seed=4)
    base, ra = env.unwrapped, env._rate_aware
    rng = np.random.default_rng(4)
    n, lim = base.model.n_joints, np.asarray(base.model.params.joint_limits)
    for k in range(25):
        env.reset(seed=100 + k)
        bars = env.filter_barriers()
        x = base.state.copy()
        x[:3] += rng.normal(0.0, 0.3, 3)
        q = rng.normal(size=4)
        x[3:7] = q / np.linalg.norm(q)
        x[7 : 7 + n] = rng.uniform(lim[:, 0], lim[:, 1])
        x[7 + n :] = rng.normal(0.0, 0.3, 6 + n)
        ctx = build_context(base.model, x, 0.0)
        u_prev = rng.uniform(-base.input_limit, base.input_limit, base.n_inputs)
        rows = ra.rows(bars, ctx, u_prev)
        a_ref, b_ref = np.array([r.a for r in rows]), np.array([r.b for r in rows])
        a, b = ra.stacked_rows(bars, ctx, u_prev)
        np.testing.assert_allclose(a, a_ref, rtol=1e-10, atol=1e-12 * np.abs(a_ref).max())
        np.testing.assert_allclose(b, b_ref, rtol=1e-10, atol=1e-10 * np.abs(b_ref).max())
        by_barrier = env.rows(ctx, u_prev)
        assert [r.name for rs in by_barrier for r in rs] == [r.name for r in rows]
        assert np.array_equal(np.array([r.b for rs in by_barrier for r in rs]), b)
    # a barrier set the kernel does not cover takes the generic rows
    joints = [JointLimitBarriers(lim)]
    a, b = ra.stacked_rows(joints, ctx, u_prev)
    ref = ra.rows(joints, ctx, u_prev)
    assert np.array_equal(b, [r.b for r in ref]) and a.shape == (2 * n, base.n_inputs)


def test_certificate_barrier_values_are_the_envs():
    env = make()
    env.reset(seed=2)
    base = env.unwrapped
    vals = env.certifier.barrier_values(base.state)
    np.testing.assert_allclose(
        vals, [base.barrier_values[n] for n in base.barrier_names], atol=1e-12
    )


def test_certified_plans_stay_safe_long_after_the_rollout_ends():
    # the tail bound: from the end of a certified rollout, braking on for 20 s keeps
    # every barrier >= its margin (here 0), with the plant = the model
    env = make()
    base, cert = env.unwrapped, env.certifier
    rng = np.random.default_rng(5)
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        for k in range(40):
            *_, info = env.step(np.sign(rng.uniform(-1, 1, 15)).astype(np.float32))
            if k % 5:
                continue
            result = cert.certify(base.state, base.last_input)
            if not result.ok:
                continue
            x, u = base.state, base.last_input
            for u_k in result.plan:
                x = base.model.step(x, u_k, base.dt)
                u = u_k
            for _ in range(150):
                u = cert.brake(x, u)
                for _ in range(4):
                    x = base.model.step(x, u, base.dt / 4)
                    assert cert.barrier_values(x).min() >= TOL
            checked += 1
    assert checked >= 4


def test_brake_respects_the_input_and_rate_box():
    env = make()
    env.reset(seed=1)
    base, rng = env.unwrapped, np.random.default_rng(1)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        lo, hi = base.input_box()
        u = env.certifier.brake(base.state, base.last_input)
        assert np.all(u >= lo) and np.all(u <= hi)


# ------------------------------------------------------------- permissive
def test_safe_actions_pass_unchanged():
    env = make()
    env.reset(seed=0)
    a = np.zeros(15, np.float32)
    copy = a.copy()
    for _ in range(3):
        *_, info = env.step(a)
        s = info["safety"]
        assert not s["intervened"] and s["source"] == "nominal" and s["correction_norm"] == 0.0
        assert np.array_equal(s["applied_input"], s["nominal_input"])
    assert np.array_equal(a, copy)  # never modified in place


def test_small_random_actions_pass_while_far_from_every_barrier():
    # sigma = 0.02 of the range (1 N): unfiltered, such actions cross barriers within
    # seconds (the joints are light), so the filter must act near the barriers; until
    # the vehicle gets there, it passes them unchanged
    env = make()
    rng = np.random.default_rng(0)
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(8):
            *_, info = env.step(np.clip(rng.normal(0, 0.02, 15), -1, 1).astype(np.float32))
            assert not info["safety"]["intervened"]


def test_small_random_actions_violate_without_the_filter():
    env = mk(REACH)
    rng = np.random.default_rng(0)
    lowest = np.inf
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(150):
            *_, term, _, info = env.step(np.clip(rng.normal(0, 0.02, 15), -1, 1).astype(np.float32))
            lowest = min(lowest, info["min_barrier"])
            if term:
                break
    assert lowest < 0


def test_first_correction_of_small_random_inputs_comes_just_before_the_violation():
    # the same action sequence unfiltered and filtered: identical until the filter's
    # first correction, which must come before the unfiltered violation (safety) and
    # not long before it (minimal intervention: at most 1 s of warning here)
    for seed in (0, 1):
        first = {}
        for filtered in (False, True):
            env = make() if filtered else mk(REACH)
            rng = np.random.default_rng(100 + seed)
            env.reset(seed=seed)
            for k in range(150):
                a = np.clip(rng.normal(0, 0.02, 15), -1, 1).astype(np.float32)
                *_, term, _, info = env.step(a)
                hit = info["safety"]["intervened"] if filtered else info["min_barrier"] < 0
                if hit:
                    first[filtered] = k
                    break
                assert not term
        assert set(first) == {False, True}, first
        assert first[False] - 10 <= first[True] <= first[False], first


def test_small_random_task_actions_pass_unchanged():
    # the default action mode: sigma = 0.02 of the range is a 2 mm set-point offset
    env = SafetyFilter(mk(REACH, action_mode="task"))
    rng = np.random.default_rng(0)
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(60):
            *_, info = env.step(np.clip(rng.normal(0, 0.02, 6), -1, 1).astype(np.float32))
            assert not info["safety"]["intervened"] and info["safety"]["source"] == "nominal"


def test_reference_controller_through_the_filter_succeeds_as_without():
    from baselines import ReferencePolicy

    for seed in (0, 1):
        returns, successes = [], []
        for filtered in (False, True):
            env = mk(REACH, max_episode_steps=300)
            env = SafetyFilter(env) if filtered else env
            policy = ReferencePolicy(env, "hierarchical")
            obs, _ = env.reset(seed=seed)
            total = 0.0
            for _ in range(300):
                obs, r, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
                total += r
                if term or trunc:
                    break
            returns.append(total)
            successes.append(info["is_success"])
        assert successes[0] == successes[1]
        assert abs(returns[1] - returns[0]) <= 0.05 * abs(returns[0])


# ------------------------------------------------------------- the wrapper
def test_info_fields_and_episode_summary():
    env = SafetyFilter(mk(REACH, max_episode_steps=4))
    env.reset(seed=0)
    for _ in range(4):
        *_, trunc, info = env.step(env.action_space.sample())
    s = info["safety"]
    for key in (
        "proposed_action",
        "nominal_input",
        "applied_action",
        "applied_input",
        "intervened",
        "correction_norm",
        "relative_correction",
        "barriers",
        "min_barrier",
        "rung",
        "source",
        "certified",
        "certificate_steps",
        "rollouts",
        "qp_status",
    ):
        assert key in s
    assert "filter_time_s" not in s  # wall clock stays out of info by default
    assert set(s["barriers"]) == set(env.unwrapped.barrier_names)
    summary = info["safety_episode"]
    assert trunc and summary["steps"] == 4
    assert sum(summary["rung_counts"].values()) == 4
    for key in ("intervention_rate", "mean_relative_correction", "min_barrier", "violations"):
        assert key in summary


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", MODES)
def test_check_env_passes_on_the_wrapped_env(env_id, mode):
    check_env(SafetyFilter(mk(env_id).unwrapped, mode=mode), skip_render_check=True)


def _rollout(env, seed, steps, rng_seed=0):
    rng = np.random.default_rng(rng_seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        out.append(obs)
    return np.array(out)


@pytest.mark.parametrize("mode", MODES)
def test_same_seed_same_rollout_on_one_wrapped_env(mode):
    env = make(mode)
    first = _rollout(env, 3, 60)
    second = _rollout(env, 3, 60)
    assert np.array_equal(first, second)


def test_pickle_mid_episode_continues_bit_for_bit():
    env = make()
    rng = np.random.default_rng(7)
    env.reset(seed=5)
    for _ in range(30):
        env.step(rng.uniform(-1, 1, 15).astype(np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(200):
        a = rng.uniform(-1, 1, 15).astype(np.float32)
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        assert np.array_equal(o1, o2) and r1 == r2
    assert np.array_equal(env.unwrapped.state, clone.unwrapped.state)


def test_action_wrappers_below_the_filter_are_refused():
    with pytest.raises(ConfigurationError, match="RescaleAction"):
        SafetyFilter(RescaleAction(mk(REACH), -2.0, 2.0))
    with pytest.raises(ConfigurationError, match="TransformAction"):
        SafetyFilter(TransformAction(mk(REACH), lambda a: -a, mk(REACH).action_space))
    outside = RescaleAction(SafetyFilter(mk(REACH)), -2.0, 2.0)  # the supported order
    outside.reset(seed=0)
    *_, info = outside.step(np.full(15, 2.0, np.float32))
    np.testing.assert_allclose(info["safety"]["proposed_action"], 1.0)


def test_env_must_apply_the_filtered_input():
    class Swap(gym.Wrapper):  # not an ActionWrapper, but steps with another input
        def step(self, action):
            self.env.unwrapped._next_input = None
            return self.env.step(action)

    env = SafetyFilter(Swap(mk(REACH)))
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="did not apply"):
        for _ in range(20):
            env.step(np.ones(15, np.float32))


def test_set_next_input_outside_the_box_raises():
    base = mk(REACH).unwrapped
    base.reset(seed=0)
    with pytest.raises(ConfigurationError, match="box"):
        base.set_next_input(np.full(15, 10.0))  # rate bound is 5 per step from rest


def test_correction_penalty_is_a_named_reward_term():
    env = make(correction_penalty=2.0)
    raw = mk(REACH)
    env.reset(seed=0)
    raw.reset(seed=0)
    a = np.ones(15, np.float32)
    for _ in range(6):
        _, reward, *_, info = env.step(a)
        diff = (info["safety"]["applied_input"] - info["safety"]["nominal_input"]) / 50.0
        term = info["reward_terms"]["filter_correction"]
        assert term == pytest.approx(-2.0 * diff @ diff)
        assert reward == pytest.approx(sum(info["reward_terms"].values()))


def test_nan_and_inf_actions_raise():
    env = make()
    env.reset(seed=0)
    for bad in (np.nan, np.inf):
        a = np.zeros(15, np.float32)
        a[0] = bad
        with pytest.raises(NonFiniteError):
            env.step(a)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "cbf"},
        {"barrier_model": "cbf"},
        {"margins": {"obstacles": 0.1}},
        {"margins": {"obstacle": -0.1}},
        {"brake_rate": 0.0},
        {"intervention_tol": 0.0},
        {"correction_penalty": float("nan")},
    ],
)
def test_bad_configuration_raises(kwargs):
    with pytest.raises(ConfigurationError):
        SafetyFilter(mk(REACH), **kwargs)


def test_station_keeping_kicks_are_bounded_and_covered_by_margins():
    env = mk(STATION, kick_probability=1.0).unwrapped
    env.reset(seed=0)
    x = env.state
    for _ in range(50):
        kicked = env._disturb(x)
        world = env.model.link_poses(x[:15])[0][:3, :3] @ (kicked[15:18] - x[15:18])
        assert np.max(np.abs(world)) <= env.kick_bound + 1e-12
        assert np.array_equal(kicked[18:], x[18:])  # a pure translation
    margins = SafetyFilter(env).margins
    assert all(margins[k] > 0 for k in margins)


def test_dummy_vec_env_and_gymnasium_vector_env():
    venv = DummyVecEnv([lambda: make() for _ in range(2)])
    venv.seed(0)
    venv.reset()
    _, _, _, infos = venv.step(np.zeros((2, 15), np.float32))
    assert all("safety" in i for i in infos)
    genv = SyncVectorEnv([lambda: make() for _ in range(2)])
    genv.reset(seed=0)
    _, _, _, _, info = genv.step(np.zeros((2, 15), np.float32))
    assert "safety" in info


def _make_filtered_env():
    from aiauv_gym.registration import register_envs as _register

    _register()
    return SafetyFilter(gym.make(REACH, action_mode="inputs"))


def test_subproc_vec_env_runs_the_filter_in_worker_processes():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([_make_filtered_env for _ in range(2)], start_method="fork")
    try:
        venv.seed(0)
        venv.reset()
        for _ in range(3):
            _, _, _, infos = venv.step(np.full((2, 15), 0.5, np.float32))
        assert all(i["safety"]["applied_action"].shape == (15,) for i in infos)
        assert all(i["min_barrier"] >= TOL for i in infos)
    finally:
        venv.close()


@pytest.mark.parametrize("action_mode", ["task", "input_rates"])
def test_filter_certifies_every_action_mode(action_mode):
    env = SafetyFilter(mk(REACH, action_mode=action_mode))
    check_env(SafetyFilter(mk(REACH, action_mode=action_mode).unwrapped), skip_render_check=True)
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        *_, info = env.step(a)
        assert info["safety"]["certified"] and info["min_barrier"] >= TOL
        assert np.array_equal(info["applied_input"], info["safety"]["applied_input"])
