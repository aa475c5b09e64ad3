"""The batched VectorSafetyFilter against N single SafetyFilter envs.

Reference path: a ``SyncVectorEnv`` of ``SafetyFilter(gym.make(id, ...))`` envs seeded
``s + i``; the filtered native vector env must give the same observations, rewards,
terminations, truncations, states and infos (``info["safety"]`` with the applied
inputs, candidates, sources, certificates; ``safety_episode``; the correction term),
bit for bit, across autoresets, with random full-scale actions (the filter intervenes
at most steps).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from helpers import assert_infos_equal

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.envs.vector import make_vector_env
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError
from aiauv_gym.wrappers import SafetyFilter, VectorSafetyFilter

REACH = "aiauv_gym/AIAUVReach-v1"
KEEP = "aiauv_gym/AIAUVStationKeeping-v1"


def _compare(env_id, kwargs, filter_kwargs=None, n=3, steps=30, limit=10, mode=None, seed=3):
    """Step both filtered vector envs with the same random actions; assert all equal.

    Returns the counts of the candidates applied (over all vehicles and steps), the
    number of episode ends and the native filter's projections by path.
    """
    mode = AutoresetMode.NEXT_STEP if mode is None else mode
    filter_kwargs = filter_kwargs or {}
    native = VectorSafetyFilter(
        make_vector_env(env_id, n, max_episode_steps=limit, autoreset_mode=mode, **kwargs),
        **filter_kwargs,
    )

    def thunk():
        return SafetyFilter(gym.make(env_id, max_episode_steps=limit, **kwargs), **filter_kwargs)

    sync = gym.vector.SyncVectorEnv([thunk] * n, autoreset_mode=mode)
    assert native.single_action_space == sync.single_action_space
    assert native.observation_space == sync.observation_space
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an uncertified start warns in both
        obs_a, info_a = native.reset(seed=seed)
        obs_b, info_b = sync.reset(seed=seed)
    assert np.array_equal(obs_a, obs_b)
    assert_infos_equal(info_a, info_b, "reset")
    rng = np.random.default_rng(seed)
    counts = np.zeros(6, dtype=int)
    ends = 0
    for k in range(steps):
        actions = rng.uniform(-1.0, 1.0, native.action_space.shape).astype(np.float32)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out_a = native.step(actions)
            out_b = sync.step(actions)
        for name, got, ref in zip(("obs", "reward", "term", "trunc"), out_a, out_b, strict=False):
            assert got.dtype == ref.dtype and np.array_equal(got, ref), f"step {k}: {name}"
        states = np.array([e.unwrapped.state for e in sync.envs])
        assert np.array_equal(native.env.state, states), f"step {k}: state"
        assert_infos_equal(out_a[4], out_b[4], f"step {k}")
        for infos in (out_b[4], out_b[4].get("final_info", {})):
            if "safety" in infos:
                got = infos["safety"]["candidate"][infos["_safety"]]
                counts += np.bincount(got, minlength=6)
        ends += int(np.sum(out_b[2] | out_b[3]))
    paths = dict(native.projection_paths, batched=native.batched_projection)
    native.close()
    sync.close()
    return counts, ends, paths


@pytest.mark.parametrize("env_id", [REACH, KEEP])
@pytest.mark.parametrize("action_mode", ["inputs", "input_rates"])
def test_bit_for_bit_with_single_filters_across_autoreset(env_id, action_mode):
    counts, ends, paths = _compare(env_id, {"action_mode": action_mode})
    assert ends >= 3  # the run crossed autoresets
    assert counts.sum() > 0
    # the default configuration projects in the compiled batch (solved or infeasible)
    assert paths["batched"] and paths["compiled"] + paths["compiled_infeasible"] > 0, paths
    print(paths)


def test_intervening_filter_with_penalty_and_same_step_autoreset():
    # full-scale random inputs without a rate bound, an obstacle margin: the filter
    # intervenes at most steps and every rung above the nominal one is reached
    kwargs = {"action_mode": "inputs", "rate_limit": float("inf")}
    counts, ends, paths = _compare(
        REACH,
        kwargs,
        {"correction_penalty": 0.5, "mode": "hierarchical"},
        n=4,
        steps=30,
        limit=12,
        mode=AutoresetMode.SAME_STEP,
    )
    assert ends >= 4
    assert counts[0] < counts.sum() / 2  # mostly corrected
    assert counts[1:4].min() > 0, counts  # projection, blend and brake all applied
    print(paths)


def test_station_keeping_kicks_and_current_reach_every_candidate():
    # kicks every step and a current the filter's model does not know: the margin
    # floor, the brake certified without margins (4) and the uncertified brake (5)
    kwargs = {"action_mode": "inputs", "current": [0.6, 0.0, 0.0], "kick_probability": 1.0}
    counts, ends, paths = _compare(KEEP, kwargs, n=4, steps=40, limit=40)
    print(paths)
    assert counts.min() > 0, counts
    assert ends >= 1


def test_disabled_autoreset():
    kwargs = {"action_mode": "inputs", "kick_probability": 1.0}
    counts, _, _ = _compare(KEEP, kwargs, n=3, steps=25, limit=30, mode=AutoresetMode.DISABLED)
    assert counts[0] < counts.sum()


def test_errors():
    venv = make_vector_env(REACH, 2, action_mode="inputs")
    with pytest.raises(ConfigurationError, match="robust"):
        VectorSafetyFilter(venv, robust=True)
    with pytest.raises(ConfigurationError):
        VectorSafetyFilter(venv, mode="bogus")
    with pytest.raises(ConfigurationError, match="AIAUVVectorEnv"):
        VectorSafetyFilter(gym.make_vec(REACH, num_envs=2, action_mode="inputs"))
    noisy = make_vector_env(
        REACH, 2, action_mode="inputs", observation_noise=0.01, feedback="estimated"
    )
    with pytest.raises(ConfigurationError, match="estimated"):
        VectorSafetyFilter(noisy)
    envs = VectorSafetyFilter(venv)
    envs.reset(seed=0)
    with pytest.raises(InputShapeError):
        envs.step(np.zeros((3, 15)))
    with pytest.raises(NonFiniteError):
        envs.step(np.full((2, 15), np.nan))
    with pytest.raises(ConfigurationError, match="box"):
        venv.step_inputs(np.zeros((2, 15)), np.full((2, 15), 1e6))


@pytest.mark.parametrize("rate_limit", [None, float("inf")])
def test_compiled_projection_is_the_single_filters_bit_for_bit(rate_limit):
    # the compiled batch against SafetyFilter._project of each vehicle, on states the
    # filter visited and candidates of three sizes around the held input
    from aiauv_gym.control.context import build_context

    kwargs = {} if rate_limit is None else {"rate_limit": rate_limit}
    envs = VectorSafetyFilter(make_vector_env(REACH, 6, action_mode="inputs", **kwargs))
    assert envs.batched_projection
    rng = np.random.default_rng(7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        envs.reset(seed=11)
        solved = held = 0
        for _ in range(6):
            envs.step(rng.uniform(-0.3, 0.3, (6, 15)).astype(np.float32))
            x, u_prev = envs.env._x, envs.env._u_prev
            for scale in (0.5, 5.0, 40.0):
                u_rl = u_prev + scale * rng.uniform(-1.0, 1.0, (6, 15))
                idx = np.arange(6)
                codes, proj = envs._project_batch(idx, u_rl, x, u_prev)
                for e in idx:
                    ctx = build_context(envs.env.envs[e].model, x[e].copy(), 0.0)
                    ref, status = envs.filters[e]._project(u_rl[e], u_prev[e].copy(), ctx)
                    if ref is None:
                        assert codes[e] == 2 and status == "held_previous_input"
                        held += 1
                    else:
                        assert codes[e] == 1 and status == "solved"
                        assert proj[e].tobytes() == ref.tobytes()
                        solved += 1
    assert solved + held == 6 * 6 * 3
    # both outcomes met (most of these QPs are infeasible: the rate-aware rows one
    # period ahead of the held input)
    assert solved >= 3 and held > 0, (solved, held)
    assert envs.projection_paths["single_filter"] == 0
