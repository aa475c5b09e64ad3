"""The safe set and the input box: one definition, used alike by every safety layer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.control.context import build_context
from aiauv_gym.control.safe_set import (
    MARGIN_KINDS,
    InputBox,
    SafeSet,
    box_interval,
    check_margins,
)
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.certificate import barrier_values

register_envs()


@pytest.fixture(scope="module")
def env():
    e = gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs").unwrapped
    e.reset(seed=4)
    return e


def test_canonical_order_names_and_kinds_agree_with_the_env(env):
    s = env.safe_set
    assert s.names == env.barrier_names == [n for b in env.barriers for n in b.names]
    assert list(env.barrier_values) == s.names
    assert len(s.kinds) == s.size == len(s.names)
    # every name belongs to its kind
    for name, kind in zip(s.names, s.kinds, strict=True):
        assert {"obstacle": "obstacle", "actuation_index": "actuation", "joint_limits": "joint"}[
            kind
        ] in name


def test_margin_vector_puts_each_kind_on_its_barriers(env):
    s = env.safe_set
    margins = {"obstacle": 0.3, "actuation_index": 0.02, "joint_limits": 0.1}
    vec = s.margin_vector(margins)
    assert vec.shape == (s.size,)
    for value, kind in zip(vec, s.kinds, strict=True):
        assert value == margins[kind]
    assert not np.any(s.margin_vector({}))


def test_compiled_barriers_are_the_safe_set_values(env):
    s = env.safe_set
    args = s.kernel_args()
    x = env.state
    out = np.empty(s.size)
    barrier_values(x, env.plant_spec.params, args.as_tuple(), out)
    ctx = build_context(env.model, x)
    np.testing.assert_allclose(out, s.values(ctx), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out, list(env.barrier_values.values()), rtol=0, atol=1e-12)


def test_shrunk_set_moves_every_boundary_by_its_margin_and_rows_do_not(env):
    s = env.safe_set
    t = {"obstacle": 0.05, "actuation_index": 0.01, "joint_limits": 0.2}
    ctx = env.context
    h = s.values(ctx)
    small = s.shrunk(t)
    np.testing.assert_allclose(small.values(ctx), h - s.margin_vector(t), atol=1e-12)
    # row tightening keeps the values (only the ECBF rows change)
    tight = s.barriers(row_tightening=t)
    np.testing.assert_array_equal(np.concatenate([b.values(ctx) for b in tight]), h)
    assert [b.tightening for b in tight] == [t["obstacle"], t["actuation_index"], t["joint_limits"]]


def test_filter_barriers_are_the_shrunk_safe_set(env):
    filt = SafetyFilter(gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs"))
    filt.reset(seed=4)
    base = filt.unwrapped
    ctx = base.context
    got = np.concatenate([b.values(ctx) for b in filt.filter_barriers()])
    want = base.safe_set.shrunk(filt.tightening).values(ctx)
    np.testing.assert_array_equal(got, want)


def test_input_box_and_its_compiled_twin_agree_bit_for_bit():
    rng = np.random.default_rng(0)
    for du in (5.0, 0.3, np.inf):
        box = InputBox(50.0, du)
        u_prev = rng.uniform(-50.0, 50.0, 200)
        u_prev[:3] = (50.0, -50.0, 0.0)
        lo, hi = box.bounds(u_prev)
        assert np.all(lo <= u_prev) and np.all(u_prev <= hi)
        assert np.all(hi - lo <= 2 * du + 1e-12) and np.all(np.abs([lo, hi]) <= 50.0)
        for j in range(u_prev.shape[0]):
            clo, chi = box_interval(u_prev[j], du, 50.0)
            assert clo.hex() == float(lo[j]).hex() and chi.hex() == float(hi[j]).hex()


def test_env_box_is_the_env_input_box(env):
    lo, hi = env.input_box()
    blo, bhi = env.box.bounds(env.last_input)
    np.testing.assert_array_equal(lo, blo)
    np.testing.assert_array_equal(hi, bhi)
    assert env.box == InputBox(env.input_limit, env.du_max)


def test_bad_margins_are_refused():
    assert check_margins(None) == dict.fromkeys(MARGIN_KINDS, 0.0)
    with pytest.raises(ConfigurationError, match="obstacle"):
        check_margins({"obstacles": 0.1})
    with pytest.raises(ConfigurationError):
        check_margins({"obstacle": -0.1})
    with pytest.raises(ConfigurationError):
        check_margins({"joint_limits": float("nan")})


def test_with_obstacles_shares_the_static_barriers(env):
    s = env.safe_set
    other = s.with_obstacles([(np.zeros(3), 0.1), (np.ones(3), 0.2)])
    assert other.n_obstacles == 2 and other.names[:2] == ["obstacle1", "obstacle2"]
    assert other.barriers()[2:] == s.barriers()[1:]
    assert isinstance(repr(SafeSet(env.model)), str)
