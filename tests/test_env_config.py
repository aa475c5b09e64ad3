"""Keyword groups of the envs: the same env flat or grouped, conflicts refused."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.envs.config import DomainConfig, ReachRewardConfig, SafetyConfig, TaskModeConfig
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.registration import register_envs

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"
SK = "aiauv_gym/AIAUVStationKeeping-v1"


def _run(env, steps=15):
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    out = []
    for _ in range(steps):
        obs, reward, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out += [obs, [reward]]
    return np.concatenate(out)


def test_grouped_keywords_build_the_same_env_bit_for_bit():
    flat = gym.make(
        REACH, action_mode="inputs", sigma_min=0.05, max_speed=10.0, w_effort=0.4, w_rate=0.0
    )
    grouped = gym.make(
        REACH,
        action_mode="inputs",
        safety=SafetyConfig(sigma_min=0.05),
        domain={"max_speed": 10.0},
        reward=ReachRewardConfig(w_effort=0.4, w_rate=0.0),
    )
    assert np.array_equal(_run(flat), _run(grouped))
    base = grouped.unwrapped
    assert base.sigma_min == 0.05 and base.max_speed == 10.0 and base.w_rate == 0.0


def test_config_reports_the_effective_values_and_rebuilds_the_env():
    env = gym.make(SK, action_mode="inputs", obstacle_margin=0.05, kick_std=0.0).unwrapped
    cfg = env.config
    assert set(cfg) == {"safety", "domain", "task_mode", "ocean", "reward", "episode"}
    assert cfg["safety"].obstacle_margin == 0.05
    assert cfg["domain"] == DomainConfig()
    assert cfg["task_mode"] == TaskModeConfig()
    again = gym.make(SK, action_mode="inputs", kick_std=0.0, **cfg)
    assert np.array_equal(
        _run(again), _run(gym.make(SK, action_mode="inputs", obstacle_margin=0.05, kick_std=0.0))
    )


def test_conflicting_or_bad_groups_are_refused():
    with pytest.raises(ConfigurationError, match="sigma_min is given twice"):
        gym.make(REACH, sigma_min=0.3, safety=SafetyConfig(sigma_min=0.2))
    with pytest.raises(ConfigurationError, match="unknown fields"):
        gym.make(REACH, domain={"max_sped": 1.0})
    with pytest.raises(ConfigurationError, match="SafetyConfig or a dict"):
        gym.make(REACH, safety=DomainConfig())
    # the same value both ways is fine
    env = gym.make(REACH, sigma_min=0.2, safety={"sigma_min": 0.2}).unwrapped
    assert env.sigma_min == 0.2
