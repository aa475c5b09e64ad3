"""Env side of the unknown ocean: plant vs nominal model, current, noise, randomisation."""

import json
import pickle

import gymnasium as gym
import numpy as np
import pytest

from aiauv_gym.envs.ocean import (
    DEFAULT_SENSOR_NOISE,
    RANDOMIZATIONS,
    DomainRandomization,
    ObservationNoise,
    RandomizationRanges,
)
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import GaussMarkovCurrent, VehicleParams
from aiauv_gym.registration import register_envs

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"


def make_env(env_id, **kw):
    """The env in inputs mode (these tests drive thruster forces and joint torques)."""
    kw.setdefault("action_mode", "inputs")
    return gym.make(env_id, **kw)


KEEP = "aiauv_gym/AIAUVStationKeeping-v1"


def _rollout(env, seed=0, steps=20, actions=None):
    obs, info = env.reset(seed=seed)
    out, states, infos = [obs], [env.unwrapped.state], [info]
    rng = np.random.default_rng(seed)
    for k in range(steps):
        a = rng.uniform(-0.3, 0.3, 15).astype(np.float32) if actions is None else actions[k]
        obs, _, term, trunc, info = env.step(a)
        out.append(obs)
        states.append(env.unwrapped.state)
        infos.append(info)
        if term or trunc:
            break
    return np.array(out), np.array(states), infos


# ------------------------------------------------------------ still water
@pytest.mark.parametrize("env_id", [REACH, KEEP])
def test_defaults_step_the_nominal_model_itself(env_id):
    base = make_env(env_id).unwrapped
    assert base.plant is base.model
    assert not base.ocean.active and not base.ocean.noisy
    assert np.array_equal(base.current_velocity, np.zeros(3))
    still = make_env(env_id, current=(0.0, 0.0, 0.0)).unwrapped
    assert still.plant is still.model


def test_a_separate_unperturbed_plant_changes_nothing_bit_for_bit():
    """The plant path (own AIAUV object) with nominal parameters: same rollout bit for bit."""
    ref = _rollout(make_env(REACH))
    env = make_env(REACH, plant_params=VehicleParams.eelume())
    assert env.unwrapped.plant is not env.unwrapped.model
    got = _rollout(env)
    assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])


# --------------------------------------------------------------- current
def test_constant_current_pushes_the_vehicle_and_the_nominal_model_does_not_know():
    c = np.array([0.4, -0.2, 0.0])
    env = make_env(REACH, current=c)
    base = env.unwrapped
    zero = [np.zeros(15, np.float32)] * 40
    _, states, infos = _rollout(env, actions=zero, steps=40)
    _, still, _ = _rollout(make_env(REACH), actions=zero, steps=40)
    drift = states[-1, :3] - states[0, :3]
    assert drift @ c / np.linalg.norm(c) > 0.5  # m, in 4 s at 0.45 m/s
    assert np.linalg.norm(still[-1, :3] - still[0, :3]) < 1e-6
    assert np.array_equal(infos[-1]["current"], c)
    assert np.array_equal(base.current_velocity, c)
    assert np.array_equal(base.model.current, np.zeros(3))
    assert base.plant is not base.model


def test_gauss_markov_current_in_the_env_is_seeded_and_varies():
    def currents(seed):
        env = make_env(KEEP, current=GaussMarkovCurrent(mean_speed=0.3, speed_std=0.1))
        _, _, infos = _rollout(env, seed=seed, steps=30)
        return np.array([i["current"] for i in infos])

    a, b, c = currents(4), currents(4), currents(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.ptp(a, axis=0).max() > 0  # it moves between steps


def test_same_seed_same_episode_with_and_without_disturbances():
    plain = make_env(REACH).unwrapped
    noisy = make_env(REACH, randomization="ocean", observation_noise=0.05).unwrapped
    for seed in (0, 1, 2):
        plain.reset(seed=seed)
        noisy.reset(seed=seed)
        assert np.array_equal(plain.state, noisy.state)
        assert np.array_equal(plain.target.position, noisy.target.position)
        assert np.array_equal(plain.obstacles[0][0], noisy.obstacles[0][0])


def test_current_model_object_is_copied_per_env():
    gm = GaussMarkovCurrent(mean_speed=0.3)
    e1, e2 = make_env(REACH, current=gm).unwrapped, make_env(REACH, current=gm).unwrapped
    assert e1.ocean.current_model is not e2.ocean.current_model
    assert e1.ocean.current_model is not gm


# -------------------------------------------------------------- mismatch
def test_failed_thruster_in_the_plant_only():
    """Thruster 2 (surge) fails in the plant: its action moves nothing; the model keeps it."""
    params = VehicleParams.eelume().perturbed(failed_thrusters=[2])
    env = make_env(REACH, plant_params=params)
    base = env.unwrapped
    a = np.zeros(15, np.float32)
    a[2] = 1.0
    _, states, _ = _rollout(env, actions=[a] * 10, steps=10)
    assert np.max(np.abs(states[-1] - states[0])) < 1e-12
    assert base.model.params.thruster_gains is None
    _, nominal, _ = _rollout(make_env(REACH), actions=[a] * 10, steps=10)
    assert np.max(np.abs(nominal[-1, :3] - nominal[0, :3])) > 1e-3


def test_plant_with_other_geometry_is_refused():
    params = VehicleParams.eelume(link_lengths=[0.6] * 9)
    with pytest.raises(ConfigurationError, match="plant_params"):
        make_env(REACH, plant_params=params)
    with pytest.raises(ConfigurationError, match="plant_params"):
        make_env(REACH, plant_params={"mass": 1.2})


@pytest.mark.parametrize(
    "kwargs",
    [
        {"feedback": "noisy"},
        {"cost_type": "squared"},
        {"observation_noise": -0.1},
        {"observation_noise": {"no_such_block": 0.1}},
        {"observation_noise": {"gravity_direction": 0.1}},  # an observation block
        {"observation_noise": ObservationNoise(observation_std={"base_position": 0.1})},
        {"observation_noise": ObservationNoise(observation_std=-0.1)},
        {"observation_noise": np.ones(5)},
        {"observation_noise": ObservationNoise(delay=-1)},
        {"randomization": "no_such_config"},
        {"randomization": "missing_file.json"},
        {"randomization": {"train": {"mass": (1.2, 1.1)}}},
        {"current": "north"},
    ],
)
def test_bad_kwargs_raise_configuration_errors(kwargs):
    with pytest.raises(ConfigurationError):
        make_env(REACH, **kwargs)


# ----------------------------------------------------------------- noise
def _blocks(env):
    """Slices of the observation blocks by name."""
    out, start = {}, 0
    for name, n in env.unwrapped.observation_structure.items():
        out[name] = slice(start, start + n)
        start += n
    return out


def _noisy_rollout(env, steps, seed=0):
    """Zero-input rollout: observations, true states and estimated states per step."""
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    out, states, est = [obs], [base.state], [base.estimated_state]
    for _ in range(steps):
        obs, *_ = env.step(np.zeros(15, np.float32))
        out.append(obs)
        states.append(base.state)
        est.append(base.estimated_state)
    return np.array(out, np.float64), np.array(states), np.array(est)


def test_sensor_noise_statistics_on_the_state_and_estimated_state():
    std, bias = 0.01, 0.003
    clean = make_env(REACH, max_episode_steps=2000)
    noisy = make_env(REACH, observation_noise={"std": std, "bias": bias}, max_episode_steps=2000)
    _, s_clean, e_clean = _noisy_rollout(clean, 400)
    o_noisy, s_noisy, est = _noisy_rollout(noisy, 400)
    assert np.array_equal(s_clean, s_noisy)  # the noise never reaches the plant
    assert np.array_equal(e_clean, s_clean)  # no noise: the estimate is the state
    err = np.delete(est - s_noisy, np.s_[3:7], axis=1)  # every entry but the quaternion
    assert np.mean(err) == pytest.approx(bias, abs=3e-4)
    assert np.std(err) == pytest.approx(std, rel=0.05)
    np.testing.assert_allclose(np.linalg.norm(est[:, 3:7], axis=1), 1.0, rtol=1e-12)
    b = _blocks(noisy)
    # the state blocks of the observation are the estimate's
    np.testing.assert_allclose(o_noisy[:, b["joint_angles"]], est[:, 7:15], atol=1e-6)
    np.testing.assert_allclose(o_noisy[:, 11:25], est[:, 15:], atol=1e-6)
    base = noisy.unwrapped
    assert np.array_equal(base.feedback_state, base.state)  # feedback="true"
    assert base.feedback_context is base.context


def test_observation_is_computed_at_the_estimated_state():
    """EE errors, obstacle position, base error and barrier values follow the estimate."""
    from aiauv_gym.control.context import build_context

    env = make_env(REACH, observation_noise={"std": 0.02, "bias": 0.01})
    clean = make_env(REACH)
    base, b = env.unwrapped, _blocks(env)
    obs, _ = env.reset(seed=1)
    clean.reset(seed=1)
    start = base.state[:3]
    for k in range(4):
        if k:
            a = np.full(15, 0.1, np.float32)
            obs, *_ = env.step(a)
            clean_obs, *_ = clean.step(a)
            assert not np.allclose(obs[b["ee_position_error"]], clean_obs[b["ee_position_error"]])
        x_hat = base.estimated_state
        n_c = base.model.n_config
        r_b = base.model.link_poses(x_hat[:n_c])[0][:3, :3]
        ee = base.model.end_effector_pose(x_hat[:n_c])
        np.testing.assert_allclose(obs[b["gravity_direction"]], -r_b[2], atol=1e-6)
        np.testing.assert_allclose(
            obs[b["ee_position_error"]], r_b.T @ (ee[:3, 3] - base.target.position), atol=1e-6
        )
        np.testing.assert_allclose(
            obs[b["obstacle_relative_position"]],
            r_b.T @ (base.obstacles[0][0] - ee[:3, 3]),
            atol=1e-6,
        )
        np.testing.assert_allclose(
            obs[b["base_position_error"]], r_b.T @ (x_hat[:3] - start), atol=1e-6
        )
        ctx = build_context(base.model, x_hat)
        h = np.concatenate([barrier.values(ctx) for barrier in base.barriers])
        np.testing.assert_allclose(
            obs[b["barrier_values"]], np.tanh(h / base._barrier_scale), atol=1e-6
        )
        np.testing.assert_allclose(
            obs[b["previous_input"]], base.last_input / base.input_limit, atol=1e-7
        )


def test_estimated_feedback_gives_the_noisy_state_and_its_context():
    env = make_env(REACH, observation_noise=0.01, feedback="estimated")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    fb = base.feedback_state
    assert np.array_equal(fb, base.estimated_state)
    np.testing.assert_allclose(obs[_blocks(env)["joint_angles"]], fb[7:15], atol=1e-6)
    assert np.array_equal(base.feedback_context.x, fb)
    assert not np.array_equal(base.feedback_context.x, base.context.x)
    env.step(np.zeros(15, np.float32))
    assert np.array_equal(base.feedback_context.x, base.feedback_state)  # follows the step


def test_noise_by_state_block_moves_only_the_entries_that_depend_on_it():
    clean = make_env(REACH)
    noisy = make_env(REACH, observation_noise={"joint_angles": 0.01})
    o_clean, _, _ = _rollout(clean, steps=5)
    o_noisy, s_noisy, _ = _rollout(noisy, steps=5)
    b = _blocks(noisy)
    for name in ("joint_angles", "ee_position_error", "obstacle_relative_position"):
        assert np.all(o_noisy[:, b[name]] != o_clean[:, b[name]]), name
    exact = (
        "gravity_direction",
        "base_linear_velocity",
        "base_angular_velocity",
        "joint_velocities",
        "base_position_error",
        "previous_input",
    )
    for name in exact:  # independent of the joint angles
        assert np.array_equal(o_noisy[:, b[name]], o_clean[:, b[name]]), name
    est = noisy.unwrapped.estimated_state
    assert np.array_equal(np.delete(est, np.s_[7:15]), np.delete(s_noisy[-1], np.s_[7:15]))


def test_observation_delay_delays_the_sensed_state_not_the_previous_input():
    clean = make_env(REACH)
    late = make_env(REACH, observation_noise=ObservationNoise(delay=2))
    o_clean, s_clean, _ = _rollout(clean, steps=8)
    o_late, _, _ = _rollout(late, steps=8)
    u = _blocks(late)["previous_input"]
    sensed = np.ones(o_late.shape[1], bool)
    sensed[u] = False
    assert np.array_equal(o_late[2:, sensed], o_clean[:-2, sensed])
    assert np.array_equal(o_late[1, sensed], o_clean[0, sensed])  # the reset state stands in
    assert np.array_equal(o_late[:, u], o_clean[:, u])  # the input is known now
    assert not np.array_equal(o_late[2:, u], o_clean[:-2, u])
    assert np.array_equal(late.unwrapped.estimated_state, s_clean[-3])


def test_extra_noise_on_an_observation_block_alone():
    std = 0.05
    clean = make_env(REACH, max_episode_steps=500)
    noisy = make_env(
        REACH,
        observation_noise=ObservationNoise(observation_std={"obstacle_relative_position": std}),
        max_episode_steps=500,
    )
    o_clean, s_clean, _ = _noisy_rollout(clean, 200)
    o_noisy, s_noisy, est = _noisy_rollout(noisy, 200)
    assert np.array_equal(est, s_noisy)  # the state itself is sensed exactly
    sl = _blocks(noisy)["obstacle_relative_position"]
    err = o_noisy[:, sl] - o_clean[:, sl]
    assert np.std(err) == pytest.approx(std, rel=0.1)
    assert np.array_equal(np.delete(o_noisy, sl, axis=1), np.delete(o_clean, sl, axis=1))


def test_noisy_env_is_seeded_bit_for_bit():
    def run(seed):
        return _rollout(make_env(REACH, observation_noise=0.02, randomization="ocean"), seed)[0]

    assert np.array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


# -------------------------------------------------------- randomisation
def _draw_episodes(randomization, n=30):
    env = make_env(REACH, randomization=randomization).unwrapped
    out = []
    for k in range(n):
        env.reset(seed=k)
        out.append(dict(env.ocean.episode, current=env.current_velocity))
    return out


def test_train_and_eval_splits_draw_from_their_ranges():
    train, evals = _draw_episodes("ocean"), _draw_episodes("ocean:eval")
    speeds = {
        name: np.array([np.linalg.norm(e["current"]) for e in eps])
        for name, eps in (("train", train), ("eval", evals))
    }
    # Gauss-Markov current starts at the drawn mean speed
    assert speeds["train"].max() <= 0.3 and speeds["eval"].min() >= 0.3
    for key in ("mass", "added_mass"):
        tr = np.array([e[key] for e in train])
        ev = np.array([e[key] for e in evals])
        assert np.all(np.abs(tr - 1) <= 0.1)
        assert np.all((np.abs(ev - 1) >= 0.1) & (np.abs(ev - 1) <= 0.2))
    gains = np.concatenate([e["thruster_gains"] for e in evals])
    assert np.all((np.abs(gains - 1) >= 0.1) & (np.abs(gains - 1) <= 0.2))
    assert all(e["split"] == "eval" for e in evals)
    assert len({e["mass"] for e in train}) == len(train)  # redrawn every episode


def test_randomized_plant_has_the_drawn_parameters():
    env = make_env(REACH, randomization="mismatch:eval").unwrapped
    env.reset(seed=7)
    ep = env.ocean.episode
    nominal = env.model.params
    plant = env.plant.params
    np.testing.assert_allclose(plant.masses, ep["mass"] * nominal.masses)
    np.testing.assert_allclose(
        plant.quadratic_damping, ep["damping"] * nominal.quadratic_damping, rtol=1e-12
    )
    expected = ep["thruster_gains"].copy()
    expected[ep["failed_thrusters"]] = 0.0
    np.testing.assert_array_equal(plant.thruster_gains, expected)
    assert env.model.params is nominal and nominal.thruster_gains is None


def test_randomization_from_dict_and_json_file(tmp_path):
    config = DomainRandomization(
        train=RandomizationRanges(current_speed=(0.1, 0.2), damping=(0.5, 0.6)),
        eval=RandomizationRanges(current_speed=[(0.0, 0.05), (0.6, 0.7)]),
    )
    path = tmp_path / "dr.json"
    path.write_text(json.dumps(config.to_dict()))
    from_file = DomainRandomization.parse(str(path))
    assert from_file.to_dict() == config.to_dict()
    evals = _draw_episodes({**config.with_split("eval").to_dict()}, n=20)
    speeds = np.array([np.linalg.norm(e["current"]) for e in evals])
    assert np.all((speeds <= 0.05) | ((speeds >= 0.6) & (speeds <= 0.7)))
    assert np.any(speeds >= 0.6)
    assert DomainRandomization.parse({"name": "current", "split": "eval"}).split == "eval"


def test_named_configs_are_valid_and_their_noise_scales_the_base_noise():
    for name in RANDOMIZATIONS:
        for split in ("train", "eval"):
            env = make_env(REACH, randomization=f"{name}:{split}")
            env.reset(seed=0)
    env = make_env(REACH, randomization="noise:eval").unwrapped
    env.reset(seed=1)
    std0, _ = DEFAULT_SENSOR_NOISE.arrays(env.ocean.state_structure)
    assert std0.shape == (env.model.n_state,)
    np.testing.assert_allclose(env.ocean._std, env.ocean.episode["noise_scale"] * std0)
    assert 1.0 <= env.ocean.episode["noise_scale"] <= 2.0


# --------------------------------------------------------------- pickling
def test_env_with_everything_on_pickles_and_continues_identically():
    env = make_env(
        KEEP,
        current=GaussMarkovCurrent(mean_speed=0.2),
        observation_noise=0.01,
        randomization="ocean",
        feedback="estimated",
    )
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(15, np.float32))
    clone = pickle.loads(pickle.dumps(env))
    a = np.full(15, 0.2, np.float32)
    for _ in range(3):
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = clone.step(a)
        assert np.array_equal(o1, o2) and r1 == r2
        assert np.array_equal(i1["current"], i2["current"])


def test_disturbed_env_passes_both_env_checkers():
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = make_env(REACH, randomization="ocean", observation_noise=0.01, feedback="estimated")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped)
