import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from aiauv_gym.envs import AIAUVReachEnv, TargetPose
from aiauv_gym.errors import ConfigurationError, NonFiniteError
from aiauv_gym.registration import ENV_IDS, register_envs

register_envs()
IDS = list(ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_both_checkers_no_warnings(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id)
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
        assert env.spec.max_episode_steps == 600


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout(env_id):
    def rollout():
        env = gym.make(env_id)
        obs, _ = env.reset(seed=3)
        env.action_space.seed(3)
        out = [obs]
        for _ in range(15):
            obs, r, *_ = env.step(env.action_space.sample())
            out += [obs, np.array([r])]
        return np.concatenate(out)

    assert np.array_equal(rollout(), rollout())


def test_env_pickles_and_continues_identically():
    env = gym.make(IDS[0], render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    a = np.full(15, 0.3, np.float32)
    assert np.array_equal(env.step(a)[0], clone.step(a)[0])


@pytest.mark.parametrize("env_id", IDS)
def test_reward_is_sum_of_terms(env_id):
    env = gym.make(env_id)
    env.reset(seed=1)
    for _ in range(5):
        _, r, _, _, info = env.step(env.action_space.sample())
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        for k, v in info["reward_terms"].items():
            assert info[f"reward_{k}"] == v
        assert info["cost"] in (0.0, 1.0)
        assert info["cost"] == float(min(info["barriers"].values()) < 0)


def test_action_scaling_without_rate_bound():
    env = AIAUVReachEnv(rate_limit=np.inf)
    env.reset(seed=0)
    a = np.linspace(-1, 1, 15).astype(np.float32)
    *_, info = env.step(a)
    assert np.allclose(info["applied_input"], 50.0 * a.astype(np.float64))
    *_, info = env.step(np.full(15, 3.0, np.float32))  # out of the box: clipped to 1
    assert np.allclose(info["applied_input"], 50.0)


def test_rate_bound_enforced():
    env = AIAUVReachEnv(rate_limit=20.0)  # 2 N per 0.1 s step
    env.reset(seed=0)
    prev = np.zeros(15)
    for k in range(4):
        *_, info = env.step(np.full(15, (-1) ** k, np.float32))
        u = info["applied_input"]
        assert np.max(np.abs(u - prev)) <= 2.0 + 1e-12
        prev = u
    assert np.max(np.abs(u)) <= 50.0


def test_unwrapped_attributes_and_reset_options():
    env = gym.make(IDS[0])
    base = env.unwrapped
    x0 = base.model.initial_state(theta=[0.5, 0, 0.5, 0, 0.5, 0, 0.5, 0])
    target = TargetPose(np.array([1.0, 1.0, 0.0]), np.array([1.0, 0, 0, 0]))
    env.reset(
        seed=0, options={"state": x0, "target": target, "obstacles": [((5.0, 5.0, 0.0), 0.3)]}
    )
    assert np.array_equal(base.state, x0)
    assert np.array_equal(base.target.position, target.position)
    assert base.obstacles[0][1] == 0.3 and base.dt == 0.1
    assert base.model.n_state == 29
    with pytest.raises(ConfigurationError):  # start inside the obstacle
        env.reset(options={"state": x0, "obstacles": [(base.context.ee_position, 0.3)]})
    with pytest.raises(ConfigurationError):
        env.reset(options={"bogus": 1})


def test_random_starts_are_inside_the_safe_set():
    env = gym.make(IDS[0])
    for seed in range(10):
        _, info = env.reset(seed=seed)
        assert info["min_barrier"] > env.unwrapped.reset_margin


def test_nan_action_raises():
    env = gym.make(IDS[0])
    env.reset(seed=0)
    a = np.zeros(15, np.float32)
    a[3] = np.nan
    with pytest.raises(NonFiniteError):
        env.step(a)


def test_rgb_render_headless():
    env = gym.make(IDS[1], render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_alive_reward_stops_when_the_episode_leaves_the_valid_domain():
    """Leaving the valid domain ends the episode and forfeits the per-step alive reward."""
    env = gym.make("aiauv_gym/AIAUVReach-v0", w_alive=2.0)
    env.reset(seed=3)
    action = np.zeros(15, dtype=np.float32)
    action[7:] = 1.0  # every joint torque at full scale: joints run past their domain
    alive = []
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(action)
        alive.append(info["reward_alive"])
        if terminated or truncated:
            break
    assert terminated and info["out_of_domain"]
    assert alive[-1] == 0.0
    assert all(a == 2.0 for a in alive[:-1]) and len(alive) > 1
