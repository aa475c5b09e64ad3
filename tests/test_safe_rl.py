"""Safe-RL interop: episode cost, graded cost, Safety-Gymnasium step tuples, vector autoreset."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import NormalizeObservation
from helpers import ToyCostEnv

from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import EpisodeCost, SafetyGymnasiumStep, SafetyGymnasiumVectorStep
from baselines import ReferencePolicy

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"


def make_env(env_id, **kw):
    """The env in inputs mode (these tests drive thruster forces and joint torques)."""
    kw.setdefault("action_mode", "inputs")
    return gym.make(env_id, **kw)


class _CostOnLastStep(ToyCostEnv):
    """Three-step episodes; cost 1 on the last step only, 0 at reset and before."""

    length = 3
    reset_info = {"cost": 0.0}

    def cost(self, k):
        return float(k == 3)


def test_episode_cost_is_the_sum_of_step_costs_at_the_end():
    env = make_env(REACH, max_episode_steps=25)
    assert any(isinstance(w, EpisodeCost) for w in _chain(env))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    costs = []
    while True:
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 15).astype(np.float32))
        costs.append(info["cost"])
        assert info["cumulative_cost"] == pytest.approx(sum(costs))
        if term or trunc:
            break
        assert "episode_cost" not in info
    assert info["episode_cost"] == pytest.approx(sum(costs))
    assert sum(costs) > 0  # full-scale random inputs do cross a barrier here


def _chain(env):
    while True:
        yield env
        if not hasattr(env, "env"):
            return
        env = env.env


def test_graded_cost_measures_how_far_the_barriers_are_crossed():
    graded = make_env(REACH, cost_type="graded")
    plain = make_env(REACH)
    graded.reset(seed=0)
    plain.reset(seed=0)
    rng = np.random.default_rng(0)
    seen = False
    for _ in range(25):
        a = rng.uniform(-1, 1, 15).astype(np.float32)
        _, _, _, _, ig = graded.step(a)
        _, _, _, _, ip = plain.step(a)
        h = np.array(list(ig["barriers"].values()))
        assert ig["cost"] == pytest.approx(np.sum(np.maximum(-h, 0.0)))
        assert ip["cost"] == float(h.min() < 0)
        assert ig["violation"] == ip["violation"] == ig["cost"]
        seen |= ig["cost"] > 0
    assert seen


def test_safety_gymnasium_step_tuple():
    env = SafetyGymnasiumStep(make_env(REACH, max_episode_steps=5))
    env.reset(seed=0)
    out = env.step(env.action_space.sample())
    assert len(out) == 6
    obs, reward, cost, terminated, truncated, info = out
    assert obs.shape == env.observation_space.shape
    assert isinstance(cost, float) and cost == info["cost"]
    assert isinstance(reward, float) and not terminated


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_autoreset_keeps_the_cost_of_the_last_step(mode):
    venv = SyncVectorEnv([_CostOnLastStep, _CostOnLastStep], autoreset_mode=mode)
    raw = SyncVectorEnv([_CostOnLastStep, _CostOnLastStep], autoreset_mode=mode)
    safe = SafetyGymnasiumVectorStep(venv)
    safe.reset(seed=0)
    raw.reset(seed=0)
    costs, raw_costs, dones = [], [], []
    for _ in range(8):
        a = np.zeros((2, 1), np.float32)
        _, _, cost, term, trunc, _ = safe.step(a)
        _, _, _, _, info = raw.step(a)
        costs.append(cost)
        raw_costs.append(np.where(info.get("_cost", False), info.get("cost", 0.0), 0.0))
        dones.append(term | trunc)
    costs, raw_costs, dones = np.array(costs), np.array(raw_costs), np.array(dones)
    np.testing.assert_array_equal(costs, dones.astype(float))  # cost exactly on episode ends
    per_episode = costs.sum(axis=0)
    assert np.all(per_episode == dones.sum(axis=0))
    if mode == AutoresetMode.SAME_STEP:  # what the wrapper fixes: the info holds the reset's
        assert raw_costs.sum() == 0


def test_reference_policy_reads_the_env_state_under_normalize_observation():
    """Decoding the state from a normalised observation crossed a barrier within 6 steps."""
    env = NormalizeObservation(make_env(REACH))
    policy = ReferencePolicy(env)
    obs, _ = env.reset(seed=0)
    lowest = np.inf
    for k in range(40):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, term, _, info = env.step(action)
        lowest = min(lowest, info["min_barrier"])
        assert not term
    assert lowest >= -1e-6
    assert np.abs(obs[:3]).max() < 10  # the observation really is normalised


def test_reference_policy_acts_on_the_env_not_on_the_observation():
    env = make_env(REACH)
    policy = ReferencePolicy(env)
    obs, _ = env.reset(seed=2)
    a1, _ = policy.predict(obs, episode_start=np.array([True]))
    a2, _ = policy.predict(np.zeros_like(obs), episode_start=np.array([False]))
    np.testing.assert_allclose(a1, a2, atol=1e-6)


def _reach_env():
    return make_env(REACH, max_episode_steps=50)


def test_reference_policy_on_a_subprocess_vec_env_matches_the_in_process_one():
    """SubprocVecEnv: the state comes through get_attr; same actions as DummyVecEnv."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    sub = SubprocVecEnv([_reach_env, _reach_env], start_method="fork")
    dummy = DummyVecEnv([_reach_env, _reach_env])
    try:
        for venv in (sub, dummy):
            venv.seed(5)
        obs_s, obs_d = sub.reset(), dummy.reset()
        p_sub, p_dummy = ReferencePolicy(sub), ReferencePolicy(dummy)
        start = np.array([True, True])
        for _ in range(3):
            a_s, _ = p_sub.predict(obs_s, episode_start=start)
            a_d, _ = p_dummy.predict(obs_d, episode_start=start)
            np.testing.assert_array_equal(a_s, a_d)
            obs_s, *_ = sub.step(a_s)
            obs_d, *_ = dummy.step(a_d)
            start = np.array([False, False])
    finally:
        sub.close()


class _CostEveryOtherStep(ToyCostEnv):
    """Cost 1 on even steps, reward 0, never terminates (the time limit ends episodes)."""

    reward = 0.0

    def cost(self, k):
        return float(k % 2 == 0)


def _episode(env):
    env.reset(seed=0)
    costs = []
    while True:
        *_, term, trunc, info = env.step(env.action_space.sample())
        costs.append(info["cost"])
        if term or trunc:
            return sum(costs), len(costs), info


def test_episode_cost_under_a_shorter_limit_given_to_make_or_to_an_outer_time_limit():
    from aiauv_gym.registration import EPISODE_COST

    toy = "aiauv_gym_test/CostEveryOtherStep-v0"
    if toy not in gym.registry:
        gym.register(
            toy, _CostEveryOtherStep, max_episode_steps=20, additional_wrappers=(EPISODE_COST,)
        )
    # the registered limit, and a shorter one through make: episode_cost on the last step
    for steps, kwargs in ((20, {}), (7, {"max_episode_steps": 7})):
        total, n, info = _episode(gym.make(toy, **kwargs))
        assert n == steps and info["episode_cost"] == total == steps // 2
    # a user's own TimeLimit outside: the wrapper cannot see that truncation, but the
    # last step's cumulative_cost is the episode's sum; EpisodeCost outermost adds it
    total, n, info = _episode(gym.wrappers.TimeLimit(gym.make(toy), 7))
    assert n == 7 and "episode_cost" not in info and info["cumulative_cost"] == total == 3
    total, n, info = _episode(EpisodeCost(gym.wrappers.TimeLimit(gym.make(toy), 7)))
    assert n == 7 and info["episode_cost"] == total == 3
    # the AIAUV ids are registered the same way: EpisodeCost outside the time limit
    env = make_env(REACH, max_episode_steps=3)
    assert isinstance(env, EpisodeCost) and isinstance(env.env, gym.wrappers.TimeLimit)
    total, n, info = _episode(env)
    assert n == 3 and info["episode_cost"] == total
