"""The frozen plant spec, the packed-parameter names and the filter's env interface."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV, packed
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import FilterableEnv, SafetyFilter, check_filterable
from aiauv_gym.wrappers.certificate import BackupCertifier

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"


@pytest.fixture(scope="module")
def env():
    e = gym.make(REACH, action_mode="inputs", rate_limit=30.0, dt=0.1).unwrapped
    e.reset(seed=5)
    return e


def test_plant_spec_is_the_env_and_its_model(env):
    spec = env.plant_spec
    assert spec.dt == env.dt and spec.n_substeps == env.model.substeps(env.dt)
    assert spec.u_max == env.input_limit and spec.du_max == env.du_max
    assert spec.params is env.model.packed_params
    assert spec.method == env.model.integrator_index and spec.ee_offset == env.model.ee_offset
    np.testing.assert_array_equal(spec.joint_limits, env.model.params.joint_limits)
    assert spec.sigma_min == env.sigma_min and spec.n_inputs == env.n_inputs
    with pytest.raises(ValueError):
        spec.joint_limits[0, 0] = 0.0  # frozen
    with pytest.raises(AttributeError):
        spec.dt = 1.0  # type: ignore[misc]


def test_packed_names_index_the_packed_parameters(env):
    pk = env.plant_spec.params
    n, p = env.model.n_joints, env.model.n_thrusters
    assert len(pk) == len(packed.NAMES)
    for i, name in enumerate(packed.NAMES):
        assert getattr(packed, name) == i
    assert pk[packed.AXES].shape == (n, 3)
    assert pk[packed.LENGTHS].shape == (n + 1,)
    assert pk[packed.THRUSTER_LINKS].shape == (p,) and pk[packed.THRUSTER_LINKS].dtype == np.int64
    assert pk[packed.THRUSTER_WRENCHES].shape == (p, 6)
    assert pk[packed.LINK_INERTIA].shape == pk[packed.ADDED_MASS].shape == (n + 1, 6, 6)
    np.testing.assert_array_equal(pk[packed.CURRENT], env.model.current)


def test_with_current_predicts_as_a_model_in_that_current(env):
    v = np.array([0.3, -0.1, 0.05])
    spec = env.plant_spec.with_current(v)
    assert not np.any(env.model.current)  # the env's model is left alone
    np.testing.assert_array_equal(spec.current, v)
    cert = BackupCertifier.from_specs(spec, env.safe_set)
    wet = AIAUV(max_substep=env.model.max_substep, current=v)
    x = env.state
    u = np.random.default_rng(1).uniform(-5, 5, env.n_inputs)
    got = cert.predict(x, u)
    assert np.array_equal(got, wet.step(x, u, env.dt))
    dry = BackupCertifier(env).predict(x, u)
    assert not np.array_equal(got, dry)


def test_plant_spec_of_a_bs3_model():
    model = AIAUV(integrator="bs3", max_substep=0.03)
    spec = PlantSpec.of(model, 0.1, 50.0, 0.1)
    assert spec.method == 1 and spec.n_substeps == 4 and spec.du_max == 50.0 * 0.1


def test_the_filter_checks_its_env_interface(env):
    assert isinstance(env, FilterableEnv)
    assert check_filterable(env) is env
    plain = gym.make("CartPole-v1")
    with pytest.raises(ConfigurationError, match="plant_spec"):
        SafetyFilter(plain)
    with pytest.raises(ConfigurationError, match="lacks"):
        check_filterable(object())
