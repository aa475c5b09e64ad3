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
REACH = "aiauv_gym/AIAUVReach-v0"


def make_env(env_id, **kw):
    """The env in inputs mode (these tests drive thruster forces and joint torques)."""
    kw.setdefault("action_mode", "inputs")
    return gym.make(env_id, **kw)


KEEP = "aiauv_gym/AIAUVStationKeeping-v0"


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
def test_observation_noise_statistics_and_estimated_state():
    std, bias = 0.01, 0.003
    clean = make_env(REACH, max_episode_steps=2000)
    noisy = make_env(REACH, observation_noise={"std": std, "bias": bias}, max_episode_steps=2000)
    zero = [np.zeros(15, np.float32)] * 400
    o_clean, s_clean, _ = _rollout(clean, actions=zero, steps=400)
    o_noisy, s_noisy, _ = _rollout(noisy, actions=zero, steps=400)
    assert np.array_equal(s_clean, s_noisy)  # the noise never reaches the plant
    err = (o_noisy.astype(np.float64) - o_clean)[:, 29:56]  # entries far from their bounds
    assert np.mean(err) == pytest.approx(bias, abs=3e-4)
    assert np.std(err) == pytest.approx(std, rel=0.05)
    base = noisy.unwrapped
    est = base.estimated_state
    assert np.linalg.norm(est[3:7]) == pytest.approx(1.0)
    np.testing.assert_allclose(est[7:], o_noisy[-1, 7:29], atol=1e-6)
    assert not np.array_equal(est, base.state)
    assert np.array_equal(base.feedback_state, base.state)  # feedback="true"
    assert base.feedback_context is base.context


def test_estimated_feedback_gives_the_noisy_state_and_its_context():
    env = make_env(REACH, observation_noise=0.01, feedback="estimated")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    fb = base.feedback_state
    assert np.array_equal(fb, base.estimated_state)
    np.testing.assert_allclose(fb[7:], obs[7:29], atol=1e-6)
    assert np.array_equal(base.feedback_context.x, fb)
    assert not np.array_equal(base.feedback_context.x, base.context.x)


def test_noise_by_block_leaves_the_other_entries_exact():
    clean = make_env(REACH)
    noisy = make_env(REACH, observation_noise={"joint_angles": 0.01})
    o_clean, _, _ = _rollout(clean, steps=5)
    o_noisy, _, _ = _rollout(noisy, steps=5)
    sl = slice(7, 15)
    assert np.all(o_noisy[:, sl] != o_clean[:, sl])
    mask = np.ones(71, bool)
    mask[sl] = False
    assert np.array_equal(o_noisy[:, mask], o_clean[:, mask])


def test_observation_delay():
    clean = make_env(REACH)
    late = make_env(REACH, observation_noise=ObservationNoise(delay=2))
    o_clean, _, _ = _rollout(clean, steps=8)
    o_late, _, _ = _rollout(late, steps=8)
    assert np.array_equal(o_late[2:], o_clean[:-2])
    assert np.array_equal(o_late[1], o_clean[0])  # the reset observation stands in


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
    std0, _ = DEFAULT_SENSOR_NOISE.arrays(env.observation_structure)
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
