"""RecordVideo with the ``video`` extra (skipped where MoviePy is not installed)."""

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.registration import register_envs

register_envs()


def test_record_video_writes_an_mp4(tmp_path):
    pytest.importorskip("moviepy", reason="needs the video extra: pip install -e '.[video]'")
    from gymnasium.wrappers import RecordVideo

    env = gym.make("aiauv_gym/AIAUVReach-v1", render_mode="rgb_array", max_episode_steps=5)
    env = RecordVideo(env, str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(env.action_space.shape, np.float32))
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
