import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from aiauv_gym.registration import register_envs
from baselines import RandomPolicy, ReferencePolicy, ZeroPolicy

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


@pytest.mark.parametrize("kind", ["hierarchical", "n_task"])
def test_reference_policy_reaches_near_target(kind):
    env = gym.make(ENV, action_mode="inputs", target_distance=(0.3, 0.3))
    policy = ReferencePolicy(env, kind)
    obs, _ = env.reset(seed=1)
    start, reached = True, False
    for _ in range(450):
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, term, _, info = env.step(action)
        assert info["min_barrier"] >= -1e-6
        if info["is_success"]:
            reached = True
            break
        assert not term
    assert reached, f"error left {info['ee_position_error']:.3f} m"


def test_policies_work_with_evaluate_policy_on_a_vec_env():
    venv = DummyVecEnv(
        [lambda: gym.make(ENV, action_mode="inputs", max_episode_steps=5) for _ in range(2)]
    )
    for policy in (RandomPolicy(), ZeroPolicy(), ReferencePolicy(venv)):
        mean, _ = evaluate_policy(policy, venv, n_eval_episodes=2, warn=False)
        assert np.isfinite(mean)
