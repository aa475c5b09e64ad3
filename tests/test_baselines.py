import gymnasium as gym
import numpy as np
import pytest
from helpers import reach_with_reference_policy
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from aiauv_gym.registration import register_envs
from baselines import RandomPolicy, ReferencePolicy, ZeroPolicy

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


@pytest.mark.parametrize("kind", ["hierarchical", "n_task"])
def test_reference_policy_reaches_near_target(kind):
    reach_with_reference_policy(kind)


def test_policies_work_with_evaluate_policy_on_a_vec_env():
    venv = DummyVecEnv(
        [lambda: gym.make(ENV, action_mode="inputs", max_episode_steps=5) for _ in range(2)]
    )
    for policy in (RandomPolicy(), ZeroPolicy(), ReferencePolicy(venv)):
        mean, _ = evaluate_policy(policy, venv, n_eval_episodes=2, warn=False)
        assert np.isfinite(mean)
