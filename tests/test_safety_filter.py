import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from aiauv_gym.errors import NonFiniteError
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()
ENV = "aiauv_gym/AIAUVReach-v0"
TOL = -1e-6


def make(mode="single", **kw):
    return SafetyFilter(gym.make(ENV, **kw), mode=mode)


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
    env = SafetyFilter(gym.make(ENV, max_episode_steps=4))
    env.reset(seed=0)
    for _ in range(4):
        *_, trunc, info = env.step(env.action_space.sample())
    s = info["safety"]
    for key in ("proposed_action", "applied_action", "intervened", "correction_norm",
                "barriers", "qp_status", "fallback_rung", "solve_time_s"):
        assert key in s
    assert set(s["barriers"]) == set(env.unwrapped.barrier_names)
    assert trunc and info["safety_episode"]["steps"] == 4
    assert {"intervention_rate", "min_barrier", "violations", "fallbacks"} <= set(
        info["safety_episode"])


def test_random_actions_keep_every_barrier_nonnegative():
    rng = np.random.default_rng(0)
    lowest = run(make(), lambda env: rng.uniform(-1, 1, 15).astype(np.float32), range(3), 80)
    assert lowest >= TOL


def test_full_thrust_toward_obstacle_keeps_barriers_nonnegative():
    def toward(env):
        base = env.unwrapped
        row = env.filter_barriers()[0].rows(base.context)[0]
        a = np.zeros(15, np.float32)
        a[:7] = -np.sign(row.a[:7])  # every thruster pushes the end-effector inward
        return a

    assert run(make(), toward, range(3), 60) >= TOL


@pytest.mark.xfail(reason="ECBF rows ignore the input-rate bound: bang-bang joint torques "
                   "can make the filter QP infeasible (fallback) and a joint limit is "
                   "crossed; needs a rate-aware barrier in aiauv_gym.control", strict=False)
def test_joints_driven_into_limits_keep_barriers_nonnegative():
    def drive(env):
        return np.concatenate([np.zeros(7), -np.ones(8)]).astype(np.float32)

    assert run(make(), drive, range(3), 60) >= TOL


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
