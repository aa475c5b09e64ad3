"""rgb_array frames: shape and type, drawn from the state alone (no trace of earlier frames)."""

import gymnasium as gym
import numpy as np

from aiauv_gym.envs.rendering import Renderer
from aiauv_gym.registration import register_envs

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"


def _frames(render_at, steps=12):
    env = gym.make(REACH, render_mode="rgb_array", action_mode="inputs")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    frames = {}
    for k in range(steps + 1):
        if k in render_at:
            frames[k] = env.render()
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    env.close()
    return frames


def test_frames_are_rgb_uint8_and_change_with_the_state():
    frames = _frames(set(range(13)))
    for f in frames.values():
        assert f.shape == (320, 640, 3) and f.dtype == np.uint8
    assert not np.array_equal(frames[0], frames[12])
    assert len({f.tobytes() for f in frames.values()}) == len(frames)  # every step moves


def test_a_reused_renderer_draws_what_a_fresh_one_draws():
    # the blitted frame after 12 earlier frames equals the first frame of a fresh figure
    every = _frames(set(range(13)))
    only_last = _frames({12})
    assert np.array_equal(every[12], only_last[12])


def test_obstacles_added_and_removed_leave_no_trace():
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 0, 3] = [0.0, 0.3, 0.6]
    ee, target = np.array([0.8, 0.0, 0.0]), np.array([1.0, 0.5, 0.0])
    many = [(np.array([0.5, -0.5, 0.0]), 0.2), (np.array([-0.5, 0.5, 0.3]), 0.1)]
    one = many[:1]
    reused = Renderer()
    with_many = reused.draw(poses, ee, target, many, 1.0)
    after = reused.draw(poses, ee, target, one, 1.0)
    fresh = Renderer().draw(poses, ee, target, one, 1.0)
    assert np.array_equal(after, fresh)
    assert not np.array_equal(with_many, fresh)  # the second obstacle was drawn, then hidden
    red = (fresh[..., 0] > 200) & (fresh[..., 1] < 200) & (fresh[..., 2] < 200)
    assert red.any()  # an obstacle is on the frame
