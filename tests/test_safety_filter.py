import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from aiauv_gym.errors import ConfigurationError, NonFiniteError
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()
ENV = "aiauv_gym/AIAUVReach-v0"
TOL = -1e-6


def make(mode="single", **kw):
    return SafetyFilter(gym.make(ENV, action_mode="inputs", **kw), mode=mode)


def run(env, policy, seeds, steps):
    lowest = np.inf
    for seed in seeds:
        env.reset(seed=seed)
        for _ in range(steps):
            _, _, term, trunc, info = env.step(policy(env))
            assert not info["input_clipped"], "the env clipped a filtered input"
            lowest = min(lowest, info["min_barrier"])
            if term or trunc:
                break
    return lowest


def test_safe_action_passes_unchanged():
    env = make()
    env.reset(seed=0)
    a = np.zeros(15, np.float32)
    copy = a.copy()
    for _ in range(3):
        *_, info = env.step(a)
        s = info["safety"]
        assert not s["intervened"] and s["correction_norm"] <= 1e-9
        assert np.array_equal(s["applied_input"], s["nominal_input"])
    assert np.array_equal(a, copy)  # never modified in place


def test_info_fields_and_episode_summary():
    env = SafetyFilter(gym.make(ENV, action_mode="inputs", max_episode_steps=4))
    env.reset(seed=0)
    for _ in range(4):
        *_, trunc, info = env.step(env.action_space.sample())
    s = info["safety"]
    for key in (
        "proposed_action",
        "applied_action",
        "intervened",
        "correction_norm",
        "barriers",
        "qp_status",
        "fallback_rung",
        "solve_time_s",
    ):
        assert key in s
    assert set(s["barriers"]) == set(env.unwrapped.barrier_names)
    assert trunc and info["safety_episode"]["steps"] == 4
    assert {"intervention_rate", "min_barrier", "violations", "fallbacks"} <= set(
        info["safety_episode"]
    )


SEEDS = range(6)
STEPS = 100


def _toward_obstacle(env, with_joints):
    """Every input pushes the end-effector into the obstacle (sign of its row)."""
    row = env.filter_barriers()[0].rows(env.unwrapped.context)[0]
    a = -np.sign(row.a)
    if not with_joints:
        a[7:] = 0.0
    return a


WORST_CASES = {
    "random": lambda env, k, rng: rng.uniform(-1, 1, 15),
    "thrust_toward_obstacle": lambda env, k, rng: _toward_obstacle(env, False),
    "thrust_and_joints_toward_obstacle": lambda env, k, rng: _toward_obstacle(env, True),
    "joints_held_at_minus_1": lambda env, k, rng: np.r_[np.zeros(7), -np.ones(8)],
    "joints_held_at_plus_1": lambda env, k, rng: np.r_[np.zeros(7), np.ones(8)],
    "bang_bang": lambda env, k, rng: rng.choice([-1.0, 1.0], 15),
    "joints_square_wave": lambda env, k, rng: np.r_[np.zeros(7), np.full(8, (-1) ** (k // 15))],
}


def episodes(env, policy, seeds=SEEDS, steps=STEPS):
    """Lowest env barrier, steps run, fallbacks; checks the box on every applied input."""
    lowest, n, fallbacks = np.inf, 0, 0
    base = env.unwrapped
    for seed in seeds:
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        for k in range(steps):
            lo, hi = base.input_box()
            _, _, term, trunc, info = env.step(policy(env, k, rng).astype(np.float32))
            u = info["safety"]["applied_input"]
            assert not info["input_clipped"], "the env clipped a filtered input"
            assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9), "rate/input box broken"
            lowest = min(lowest, info["min_barrier"])
            n += 1
            fallbacks += info["safety"]["fallback_rung"] > 0
            if term or trunc:
                break
    return lowest, n, fallbacks


@pytest.mark.parametrize("case", list(WORST_CASES))
def test_worst_case_agents_keep_every_barrier_nonnegative(case):
    lowest, n, _ = episodes(make(), WORST_CASES[case])
    assert n >= 0.8 * len(SEEDS) * STEPS  # the episodes really ran
    assert lowest >= TOL, f"{case}: min h = {lowest:.4f}"


def test_plain_ecbf_rows_are_selectable_and_lose_invariance_under_the_rate_bound():
    env = SafetyFilter(gym.make(ENV, action_mode="inputs"), barrier_model="ecbf")
    lowest, _, fallbacks = episodes(env, WORST_CASES["joints_held_at_minus_1"], range(1))
    assert lowest < 0 and fallbacks > 0  # the failure the rate-aware rows remove


def test_bad_barrier_model_raises():
    with pytest.raises(ConfigurationError):
        SafetyFilter(gym.make(ENV, action_mode="inputs"), barrier_model="cbf")


def test_inputs_that_satisfy_every_row_pass_unchanged():
    env = make()
    rng = np.random.default_rng(3)
    env.reset(seed=3)
    for _ in range(20):
        base = env.unwrapped
        _, first = env.filter_input(base.scale_action(rng.uniform(-1, 1, 15))[1])
        rows = [r for rs in env.rows(base.context, base.last_input) for r in rs]
        assert first.rung == 0 and all(r.a @ first.u >= r.b - 1e-7 for r in rows)
        _, again = env.filter_input(first.u)  # a safe input: satisfies every row
        np.testing.assert_allclose(again.u, first.u, atol=1e-6)
        env.step(first.u / base.input_limit)


def test_rate_aware_rows_share_the_ecbf_input_direction():
    env = make()
    env.reset(seed=1)
    for _ in range(5):
        env.step(np.full(15, 0.5, np.float32))
    base = env.unwrapped
    rate_rows = [r for rs in env.rows(base.context, base.last_input) for r in rs]
    ecbf_rows = [r for b in env.filter_barriers() for r in b.rows(base.context)]
    for new, old in zip(rate_rows, ecbf_rows, strict=True):
        assert new.name == old.name
        np.testing.assert_allclose(new.a, old.a)  # a = J_h M^-1 B for both


def test_obstacle_barrier_has_priority_in_hierarchical_mode():
    env = make("hierarchical")
    env.reset(seed=0)
    *_, info = env.step(np.zeros(15, np.float32))
    assert info["safety"]["qp_status"] == "solved"
    assert env._qp.n_levels == 2


def test_nan_and_inf_actions_raise():
    env = make()
    env.reset(seed=0)
    for bad in (np.nan, np.inf):
        a = np.zeros(15, np.float32)
        a[0] = bad
        with pytest.raises(NonFiniteError):
            env.step(a)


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


def test_filter_pickles():
    import pickle

    env = make()
    env.reset(seed=0)
    env.step(np.zeros(15, np.float32))
    clone = pickle.loads(pickle.dumps(env))
    a = np.full(15, 0.2, np.float32)
    assert np.array_equal(env.step(a)[0], clone.step(a)[0])


def _make_filtered_env():
    from aiauv_gym.registration import register_envs as _register

    _register()
    return SafetyFilter(gym.make(ENV, action_mode="inputs"))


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
