"""The native batched vector env against Gymnasium's SyncVectorEnv of single envs.

Reference path: ``gym.make_vec(id, vectorization_mode="sync")`` steps N real single
envs (``gym.make``, time limit and episode cost included) seeded ``s + i``; the
native env must give the same observations, rewards, terminations, truncations,
states and infos, bit for bit (``np.array_equal``), across autoresets.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from helpers import assert_infos_equal

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.envs import _vector_kernels as kern
from aiauv_gym.envs.vector import AIAUVVectorEnv, make_vector_env
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError
from aiauv_gym.model import vecops

REACH = "aiauv_gym/AIAUVReach-v1"
KEEP = "aiauv_gym/AIAUVStationKeeping-v1"


def _compare(env_id, kwargs, n=3, steps=40, limit=12, mode=AutoresetMode.NEXT_STEP, seed=5):
    """Step both vector envs with the same random actions; assert every output equal."""
    native = make_vector_env(env_id, n, max_episode_steps=limit, autoreset_mode=mode, **kwargs)
    sync = gym.make_vec(
        env_id,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        max_episode_steps=limit,
        **kwargs,
    )
    assert native.single_observation_space == sync.single_observation_space
    assert native.single_action_space == sync.single_action_space
    assert native.action_space == sync.action_space
    assert native.observation_space == sync.observation_space
    obs_a, info_a = native.reset(seed=seed)
    obs_b, info_b = sync.reset(seed=seed)
    assert np.array_equal(obs_a, obs_b)
    assert_infos_equal(info_a, info_b, "reset")
    rng = np.random.default_rng(seed)
    ends = 0
    for k in range(steps):
        actions = rng.uniform(-1.0, 1.0, native.action_space.shape).astype(np.float32)
        out_a = native.step(actions)
        out_b = sync.step(actions)
        for name, got, ref in zip(("obs", "reward", "term", "trunc"), out_a, out_b, strict=False):
            assert got.dtype == ref.dtype and np.array_equal(got, ref), f"step {k}: {name}"
        states = np.array([e.unwrapped.state for e in sync.envs])
        assert np.array_equal(native.state, states), f"step {k}: state"
        assert_infos_equal(out_a[4], out_b[4], f"step {k}")
        ends += int(np.sum(out_b[2] | out_b[3]))
    native.close()
    sync.close()
    return ends


@pytest.mark.parametrize("env_id", [REACH, KEEP])
@pytest.mark.parametrize("action_mode", ["inputs", "input_rates", "task", "task_rates"])
def test_bit_for_bit_with_single_envs_across_autoreset(env_id, action_mode):
    ends = _compare(env_id, {"action_mode": action_mode})
    assert ends >= 3  # the run crossed autoresets (time limit 12, or leaving the domain)


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_autoreset_modes_with_terminations(mode):
    # full-scale random inputs without a rate bound leave the valid domain quickly
    kwargs = {"action_mode": "inputs", "rate_limit": float("inf"), "cost_type": "graded"}
    ends = _compare(REACH, kwargs, steps=30, limit=25, mode=mode)
    assert ends >= 3


def test_task_rates_same_step_autoreset_and_no_barriers():
    # the set-point state survives SAME_STEP resets; task_barriers=False: nominal QP only
    ends = _compare(REACH, {"action_mode": "task_rates"}, steps=30, mode=AutoresetMode.SAME_STEP)
    assert ends >= 3
    _compare(KEEP, {"action_mode": "task", "task_barriers": False}, n=2, steps=15)


def test_task_qp_failure_ladder_reported_per_vehicle(monkeypatch):
    # every DAQP and Clarabel solve fails: each vehicle walks the single env's ladder
    # to rung 3 (hold the previous input) and reports it, as the single env does
    from aiauv_gym.control import qp as qp_mod

    def daqp_fails(self, pr):
        return np.empty(0), -1, 0

    def clarabel_fails(self, pr):
        return qp_mod._failed("PrimalInfeasible", 0.0, 0, "clarabel", "")

    monkeypatch.setattr(qp_mod._DaqpBackend, "_run", daqp_fails)
    monkeypatch.setattr(qp_mod._ClarabelBackend, "solve", clarabel_fails)
    native = make_vector_env(REACH, 2, action_mode="task_rates")
    native.reset(seed=3)
    rng = np.random.default_rng(3)
    u_prev = native.last_input
    infos = native.step(rng.uniform(-1, 1, (2, 6)))[4]
    assert np.all(infos["task"]["fallback"] == 3)
    assert list(infos["task"]["qp_status"]) == ["held_previous_input"] * 2
    assert np.array_equal(native.last_input, u_prev)  # held (inside the box at rest)
    _compare(REACH, {"action_mode": "task_rates"}, n=2, steps=5)


def test_ocean_randomisation_noise_and_kicks_per_vehicle():
    # Gauss-Markov currents, plant mismatch and sensor noise drawn per vehicle from the
    # single envs' generators; station-keeping kicks every step with probability 0.5
    kwargs = {
        "action_mode": "input_rates",
        "randomization": "ocean",
        "kick_probability": 0.5,
        "observation_blocks": ["ee_position_error", "barrier_values", "previous_input"],
        "terminate_on_violation": True,
    }
    _compare(KEEP, kwargs, n=3, steps=25, limit=10)


def test_disabled_autoreset_with_reset_mask():
    n, limit = 2, 4
    native = make_vector_env(
        REACH, n, action_mode="inputs", max_episode_steps=limit, autoreset_mode="Disabled"
    )
    sync = gym.make_vec(
        REACH,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED},
        max_episode_steps=limit,
        action_mode="inputs",
    )
    native.reset(seed=1)
    sync.reset(seed=1)
    actions = np.zeros((n, 15), dtype=np.float32)
    for _ in range(limit):
        a, b = native.step(actions), sync.step(actions)
    assert np.all(a[3]) and np.all(b[3])
    with pytest.raises(ConfigurationError):
        native.step(actions)
    mask = np.array([True, False])
    obs_a, info_a = native.reset(options={"reset_mask": mask})
    obs_b, info_b = sync.reset(options={"reset_mask": mask.copy()})
    assert np.array_equal(obs_a, obs_b)
    assert_infos_equal(info_a, info_b, "masked reset")


def test_make_vec_entry_point_and_errors():
    assert AIAUVVectorEnv(REACH, 2).single_action_space.shape == (6,)  # default "task"
    with pytest.raises(ConfigurationError, match="noise"):
        AIAUVVectorEnv(REACH, 2, action_mode="task_rates", randomization="ocean")
    with pytest.raises(ConfigurationError, match="action_mode"):
        AIAUVVectorEnv(REACH, 2, action_mode="torques")
    with pytest.raises(ConfigurationError):
        AIAUVVectorEnv(REACH, 0, action_mode="inputs")
    env = make_vector_env(KEEP, 4, action_mode="inputs")
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    env.reset(seed=0)
    assert env.state.shape == (4, 29)
    with pytest.raises(InputShapeError):
        env.step(np.zeros((3, 15)))
    with pytest.raises(NonFiniteError):
        env.step(np.full((4, 15), np.nan))


def test_kernel_sums_match_numpy():
    rng = np.random.default_rng(0)
    for n in (1, 3, 7, 8, 15, 18, 29, 64):
        for _ in range(200):
            a = rng.normal(size=n) * 10.0 ** rng.integers(-3, 3)
            assert kern.pairwise_sum(a) == np.sum(a)


def test_fixed_order_vector_ops():
    """vecops sums left to right in IEEE doubles (no BLAS, no fused multiply-add)."""
    rng = np.random.default_rng(1)
    for n in (1, 3, 15, 18):
        for _ in range(200):
            a, b = rng.normal(size=(2, n)) * 10.0 ** rng.integers(-3, 3)
            s = 0.0
            for x, y in zip(a.tolist(), b.tolist(), strict=True):
                s += x * y  # Python floats: one rounding per product and per sum
            assert vecops.dot(a, b) == s
            assert kern.dot_seq(a, b) == s
            assert vecops.norm(a) == math.sqrt(vecops.dot(a, a))
            assert abs(vecops.dot(a, b) - float(a @ b)) <= 1e-12 * float(np.abs(a) @ np.abs(b))
    for _ in range(200):
        rot, v = rng.normal(size=(3, 3)), rng.normal(size=3)
        want = [rot[0, r] * v[0] + rot[1, r] * v[1] + rot[2, r] * v[2] for r in range(3)]
        assert vecops.rt_times(rot, v).tolist() == want
        assert np.allclose(vecops.rt_times(rot, v), rot.T @ v, rtol=1e-14, atol=1e-14)


def test_aiauv_make_vec_modes():
    native = aiauv_gym.make_vec(REACH, 2, action_mode="inputs")
    assert isinstance(native, AIAUVVectorEnv)
    assert native.max_episode_steps == gym.spec(REACH).max_episode_steps
    sync = aiauv_gym.make_vec(REACH, 2, vectorization_mode="sync", action_mode="inputs")
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    # Gymnasium's own make_vec is unchanged: a SyncVectorEnv of gym.make envs
    assert isinstance(gym.make_vec(REACH, num_envs=2), gym.vector.SyncVectorEnv)
    with pytest.raises(ConfigurationError):
        aiauv_gym.make_vec("aiauv_gym/Nope-v0", 2, action_mode="inputs")


def test_precision_term_is_the_single_envs_formula_to_the_last_bit():
    # the single env computes exp(-((d / s) ** 2)) with Python's ** (libm pow), which
    # differs from d / s * (d / s) in the last bit for about 0.07 % of distances
    import math

    n = 256
    env = make_vector_env(REACH, n, action_mode="inputs", max_episode_steps=50)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    scale = env.envs[0].precision_scale
    for _ in range(20):
        *_, infos = env.step(rng.uniform(-1.0, 1.0, (n, 15)))
        stepped = infos["_reward_precision"]  # not the vehicles reset instead
        err = infos["ee_position_error"][stepped]
        ref = [env.envs[0].w_precision * math.exp(-((float(d) / scale) ** 2)) for d in err]
        assert np.array_equal(infos["reward_precision"][stepped], np.array(ref))


def test_add_infos_is_add_info_per_item():
    """The batched info merge gives the dict of Gymnasium's ``_add_info`` called per item."""
    env = make_vector_env(REACH, 5, action_mode="inputs")
    rng = np.random.default_rng(0)

    def info(k):
        out = {
            "cost": float(rng.uniform()),
            "n": int(k),
            "ok": bool(k % 2),
            "arr": rng.normal(size=3),
            "nested": {"a": float(k), "deep": {"b": k}},
        }
        return out

    base = {"cost": np.arange(5.0), "_cost": np.array([1, 0, 0, 1, 0], dtype=bool)}
    for items in (
        [(1, info(1)), (4, info(4)), (2, info(2))],  # same keys: the batched path
        [(0, info(0)), (3, {"cost": 1.0, "other": "x"})],  # keys differ: per item
    ):
        ref: dict = {k: v.copy() for k, v in base.items()}
        for i, item in items:
            ref = env._add_info(ref, item, i)
        got = env._add_infos({k: v.copy() for k, v in base.items()}, items)
        assert_infos_equal(got, ref, "add_infos")
        assert list(got) == list(ref)
    env.close()
