"""The detour task AIAUVReachAround-v1: registration, spaces, geometry, draws, baselines."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from helpers import load_script
from scipy.spatial.transform import Rotation

from aiauv_gym.envs.config import DetourConfig
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.safe_rl import EpisodeCost
from baselines.detour import DetourWaypointPolicy, measure, segment_clears

register_envs()
ID = "aiauv_gym/AIAUVReachAround-v1"
ROOT = Path(__file__).resolve().parents[1]


def _blocks(env):
    out, start = {}, 0
    for name, size in env.unwrapped.observation_structure.items():
        out[name] = slice(start, start + size)
        start += size
    return out


def _closest_distance(p, q, c):
    """Distance from c to the segment p -> q, by dense sampling (independent of the env)."""
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    return float(np.min(np.linalg.norm(p + s * (q - p) - c, axis=1)))


def test_registration_wrappers_and_spaces():
    spec = gym.spec(ID)
    assert spec.max_episode_steps == 600
    assert [w.name for w in spec.additional_wrappers] == ["EpisodeCost"]
    env = gym.make(ID)
    assert isinstance(env, EpisodeCost)
    base = env.unwrapped
    assert base.action_mode == "task" and env.action_space.shape == (6,)
    s = base.observation_structure
    assert s["obstacle_relative_position"] == 9 and s["obstacle_safety_radius"] == 3
    assert s["barrier_values"] == 3 + 1 + 16
    names = list(s)
    assert names.index("obstacle_safety_radius") == names.index("obstacle_relative_position") + 1
    assert env.observation_space.shape == (81,) == (sum(s.values()),)
    rates = gym.make(ID, action_mode="task_rates")
    assert rates.observation_space.shape == (87,)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert len(info["barriers"]) == 20 and list(info["barriers"])[:3] == [
        "obstacle1",
        "obstacle2",
        "obstacle3",
    ]
    # the Reach layout is untouched by the base class's obstacle count
    reach = gym.make("aiauv_gym/AIAUVReach-v1").unwrapped.observation_structure
    assert reach["obstacle_relative_position"] == 3 and reach["barrier_values"] == 18
    assert sum(reach.values()) == 70


@pytest.mark.parametrize("mode", ["inputs", "task_rates"])
def test_obstacle_blocks_are_the_centres_minus_the_ee_in_the_base_frame(mode):
    env = gym.make(ID, action_mode=mode)
    base = env.unwrapped
    sl = _blocks(env)
    rng = np.random.default_rng(3)
    for seed in (1, 2):
        obs, _ = env.reset(seed=seed)
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        x = base.state
        eta, eps = x[3], x[4:7]
        r_wb = Rotation.from_quat([*eps, eta]).as_matrix()  # scipy: scalar last
        p_e = base.model.end_effector_pose(x[: base.model.n_config])[:3, 3]
        expected = np.concatenate([r_wb.T @ (c - p_e) for c, _ in base.obstacles])
        np.testing.assert_allclose(obs[sl["obstacle_relative_position"]], expected, atol=1e-5)
        radii = [r + base.obstacle_margin for _, r in base.obstacles]
        np.testing.assert_allclose(obs[sl["obstacle_safety_radius"]], radii, rtol=1e-6)
        # the barrier of obstacle i is ||p_e - c_i|| - R_i: consistent with the block
        h = [base.barrier_values[f"obstacle{i + 1}"] for i in range(3)]
        np.testing.assert_allclose(
            h, np.linalg.norm(expected.reshape(3, 3), axis=1) - radii, atol=1e-5
        )


def test_observation_blocks_select_the_obstacle_entries():
    blocks = ["obstacle_relative_position", "obstacle_safety_radius"]
    env = gym.make(ID, observation_blocks=blocks)
    full = gym.make(ID)
    obs, _ = env.reset(seed=4)
    obs_full, _ = full.reset(seed=4)
    sl = _blocks(full)
    np.testing.assert_array_equal(
        obs, np.concatenate([obs_full[sl[b]] for b in blocks]).astype(np.float32)
    )


def test_every_draw_blocks_the_straight_line_and_starts_safe():
    env = gym.make(ID)
    base = env.unwrapped
    cfg = DetourConfig()
    for seed in range(40):
        _, info = env.reset(seed=seed)
        p0 = base.context.ee_position
        target = base.target.position
        obstacles = base.obstacles
        assert len(obstacles) == 3
        assert info["min_barrier"] > base.reset_margin  # the start is safe
        radii = np.array([r + base.obstacle_margin for _, r in obstacles])
        centres = np.array([c for c, _ in obstacles])
        assert np.all(radii - base.obstacle_margin >= cfg.obstacle_radius[0] - 1e-12)
        for c, big_r in zip(centres, radii, strict=True):
            # the segment EE -> target crosses every safety ball ...
            assert _closest_distance(p0, target, c) < big_r
            # ... while both ends lie outside it (the target can be reached safely)
            assert np.linalg.norm(p0 - c) - big_r > base.reset_margin
            assert np.linalg.norm(target - c) - big_r > 0.0
        # the gaps are measured along the line, from the wall's dimples: the first and
        # last points of the segment inside the union of the balls
        s = np.linspace(0.0, 1.0, 20001)[:, None]
        seg = p0 + s * (target - p0)
        inside = np.any(np.linalg.norm(seg[:, None, :] - centres, axis=2) < radii, axis=1)
        length = np.linalg.norm(target - p0)
        first, last = s[inside][0, 0] * length, (1.0 - s[inside][-1, 0]) * length
        assert cfg.start_gap[0] - 1e-3 <= first <= cfg.start_gap[1] + 1e-3
        # the target sits up to target_offset off the line: its gap along the line
        # then shrinks a little below target_gap (never below 0.5 target_gap here)
        assert 0.5 * cfg.target_gap[0] <= last <= cfg.target_gap[1] + 1e-3
        # the balls overlap pairwise: one wall, no way through between them
        for i in range(3):
            for j in range(i + 1, 3):
                assert np.linalg.norm(centres[i] - centres[j]) < radii[i] + radii[j]
        assert not segment_clears(p0, target, centres, radii)


def test_segment_clears_agrees_with_dense_sampling():
    rng = np.random.default_rng(0)
    for _ in range(200):
        p, q = rng.uniform(-1, 1, (2, 3))
        c = rng.uniform(-1, 1, (2, 3))
        r = rng.uniform(0.05, 0.5, 2)
        dense = all(_closest_distance(p, q, ci) >= ri + 1e-4 for ci, ri in zip(c, r, strict=True))
        near = any(
            abs(_closest_distance(p, q, ci) - ri) < 1e-4 for ci, ri in zip(c, r, strict=True)
        )
        if not near:
            assert segment_clears(p, q, c, r) == dense


def test_detour_group_and_bad_keywords():
    flat = gym.make(ID, spread=(0.6, 0.6), target_offset=0.01).unwrapped
    grouped = gym.make(ID, detour={"spread": (0.6, 0.6), "target_offset": 0.01}).unwrapped
    assert (
        flat.config["detour"]
        == grouped.config["detour"]
        == DetourConfig(spread=(0.6, 0.6), target_offset=0.01)
    )
    o1, _ = flat.reset(seed=7)
    o2, _ = grouped.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    for kwargs in (
        {"target_distance": (0.2, 0.4)},
        {"target_offset": 0.05},  # the line could miss a ball
        {"spread": (0.5, 1.2)},
        {"start_gap": (0.01, 0.1)},  # not above reset_margin
        {"obstacle_radius": (0.0, 0.1)},
        {"start_gap": "far"},
        {"episode": {"obstacle_radius": (0.1, 0.2)}},
    ):
        with pytest.raises((ConfigurationError, gym.error.Error, TypeError)) as exc:
            gym.make(ID, **kwargs)
        assert isinstance(exc.value, ConfigurationError) or "ConfigurationError" in repr(
            exc.value.__cause__
        ), kwargs
    env = gym.make(ID)
    with pytest.raises(ConfigurationError, match="exactly 3 obstacle"):
        env.reset(seed=0, options={"obstacles": [([2.0, 0.0, 0.0], 0.1)]})


def test_reach_still_takes_exactly_one_obstacle():
    env = gym.make("aiauv_gym/AIAUVReach-v1")
    with pytest.raises(ConfigurationError, match="exactly 1 obstacle"):
        env.reset(seed=0, options={"obstacles": [([2.0, 0, 0], 0.1), ([3.0, 0, 0], 0.1)]})


def test_waypoint_policy_detours_safely_under_the_filter():
    env = SafetyFilter(gym.make(ID, max_episode_steps=150))
    policy = DetourWaypointPolicy(env)
    base = env.unwrapped
    obs, _ = env.reset(seed=100_000)
    p0 = base.context.ee_position
    u = base.target.position - p0
    u /= np.linalg.norm(u)
    plan = policy.plan()
    assert len(plan) == 3
    centres = np.array([c for c, _ in base.obstacles])
    radii = np.array([r + base.obstacle_margin for _, r in base.obstacles])
    for a, b in zip([p0, *plan[:-1]], plan, strict=False):
        assert segment_clears(a, b, centres, radii)  # a way round outside every ball
    start, lateral = True, []
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs, start))
        start = False
        assert info["cost"] == 0.0 and info["min_barrier"] >= 0.0
        assert info["safety"]["certified"]
        d = base.context.ee_position - p0
        lateral.append(np.linalg.norm(d - (d @ u) * u))
        if term or trunc:
            break
    assert trunc and not term
    # it goes round: off the line by more than the wall's dimple allows
    assert max(lateral) > 0.15


def test_the_native_vector_env_refuses_the_three_obstacle_id():
    from aiauv_gym.envs.vector import AIAUVVectorEnv
    from aiauv_gym.registration import make_vec

    with pytest.raises(ConfigurationError, match="one-obstacle"):
        AIAUVVectorEnv(ID, 2, action_mode="inputs")
    with pytest.raises(ConfigurationError, match="no native vector env"):
        make_vec(ID, 2, action_mode="inputs")
    envs = make_vec(ID, 2, vectorization_mode="sync", action_mode="inputs")
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 81)
    envs.close()


def test_waypoint_policy_needs_task_mode():
    with pytest.raises(ConfigurationError, match="task"):
        DetourWaypointPolicy(gym.make(ID, action_mode="task_rates"))
    with pytest.raises(ConfigurationError):
        DetourWaypointPolicy(gym.make(ID), clearance=0.0)


def test_reference_policy_holds_every_obstacle():
    from baselines.policies import ReferencePolicy

    env = gym.make(ID, action_mode="inputs")
    policy = ReferencePolicy(env)
    obs, _ = env.reset(seed=1)
    policy.act(obs, 0, True)
    tasks = policy._slots[0]["tasks"]
    names = [n for b in tasks.barriers for n in b.names]
    assert sum(n.startswith("obstacle") for n in names) == 3
    centres = sorted(tuple(b.center) for b in tasks.barriers if hasattr(b, "center"))
    assert centres == sorted(tuple(c) for c, _ in env.unwrapped.obstacles)


def test_detour_baselines_script_refuses_bad_options():
    script = ROOT / "scripts" / "detour_baselines.py"
    for argv in (["--episodes", "0"], ["--policies", "bogus"], ["--doc", "missing.md"]):
        proc = subprocess.run(
            [sys.executable, str(script), *argv], capture_output=True, text=True, cwd=ROOT
        )
        assert proc.returncode == 2, proc.stderr[-2000:]
        assert "error:" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_reference_stalls_and_the_waypoint_detour_succeeds_on_20_episodes():
    seeds = list(range(100_000, 100_020))
    ref = measure("reference", seeds)
    way = measure("waypoint", seeds)
    assert np.mean(ref["success"]) <= 0.5
    assert np.mean(way["success"]) > np.mean(ref["success"])
    assert np.mean(way["success"]) > 0.5
    assert sum(way["violations"]) == 0


# ------------------------------------------------------------ the "path" reward shaping
def test_path_distance_is_straight_where_clear_and_longer_where_blocked():
    from aiauv_gym.envs.reach_around import PASS_CLEARANCE, detour_distance, pass_points

    env = gym.make(ID).unwrapped
    rng = np.random.default_rng(0)
    for seed in range(5):
        env.reset(seed=seed)
        centres = np.array([c for c, _ in env.obstacles])
        radii = env.safety_radii
        t = env.target.position
        p0 = env.target.position + env._pos_err
        passes, to_target = pass_points(p0, t, centres, radii)
        # every pass point lies outside every ball by the clearance (independent check)
        gaps = np.linalg.norm(passes[:, None, :] - centres[None], axis=2) - radii
        assert np.min(gaps) >= PASS_CLEARANCE - 1e-12
        np.testing.assert_allclose(to_target, np.linalg.norm(passes - t, axis=1))
        # the start is blocked (the wall covers the line): the way round is longer
        assert not segment_clears(p0, t, centres, radii)
        d0 = detour_distance(p0, t, centres, radii, passes, to_target)
        assert d0 > np.linalg.norm(t - p0) + 1e-3
        assert d0 == pytest.approx(env.path_distance())
        for _ in range(50):
            p = p0 + rng.normal(0.0, 0.3, 3)
            d = detour_distance(p, t, centres, radii, passes, to_target)
            straight = np.linalg.norm(t - p)
            assert d >= straight - 1e-12
            if segment_clears(p, t, centres, radii):
                assert d == pytest.approx(straight)


def test_path_shaping_has_no_optimum_in_front_of_the_wall():
    """At the dimple the straight distance grows sideways; the way round shrinks."""
    from aiauv_gym.envs.reach_around import detour_distance

    env = gym.make(ID).unwrapped
    for seed in range(5):
        env.reset(seed=seed)
        centres = np.array([c for c, _ in env.obstacles])
        radii = env.safety_radii
        t = env.target.position
        p0 = t + env._pos_err
        axis = (t - p0) / np.linalg.norm(t - p0)
        # the point in front of the dimple: on the line, 1 cm outside the nearest ball
        s = np.linspace(0.0, 1.0, 4001)
        line = p0 + s[:, None] * (t - p0)
        outside = np.all(np.linalg.norm(line[:, None] - centres, axis=2) > radii + 0.01, axis=1)
        dimple = line[max(int(np.argmin(outside)) - 1, 0)]  # the last one 1 cm clear
        straight = np.linalg.norm(t - dimple)
        path = detour_distance(dimple, t, centres, radii, env._passes, env._pass_to_target)
        best = min(
            detour_distance(dimple + 0.02 * n, t, centres, radii, env._passes, env._pass_to_target)
            - path
            for n in (np.cross(axis, e) for e in np.eye(3))
            if np.linalg.norm(n) > 0.1
        )
        # some sideways 2-cm move shortens the way round, while every one lengthens
        # the straight distance (to second order): the straight one has its optimum here
        assert best < -1e-3
        for e in np.eye(3):
            n = np.cross(axis, e)
            if np.linalg.norm(n) > 0.1:
                n /= np.linalg.norm(n)
                assert np.linalg.norm(t - dimple - 0.02 * n) > straight


def test_shaping_terms_and_the_euclidean_option():
    path = gym.make(ID, action_mode="inputs").unwrapped
    flat = gym.make(ID, action_mode="inputs", shaping="euclidean").unwrapped
    assert path.config["detour"].shaping == "path"
    for env in (path, flat):
        env.reset(seed=1)
        _, _, _, _, info = env.step(np.zeros(15, np.float32))
        err = float(np.linalg.norm(env._pos_err))
        d = env.path_distance()
        terms = info["reward_terms"]
        assert terms["position"] == pytest.approx(
            env.w_position * (1.0 - np.tanh(d / env.position_scale))
        )
        assert terms["precision"] == pytest.approx(
            env.w_precision * np.exp(-((err / env.precision_scale) ** 2))
        )
        if env is flat:
            assert d == err
        else:
            assert d > err
    with pytest.raises(ConfigurationError, match="shaping"):
        gym.make(ID, shaping="geodesic")


def test_detour_endings_pools_saved_runs(tmp_path):
    script = ROOT / "scripts" / "detour_endings.py"
    a = {"success": [1.0, 0.0], "error": [0.03, 0.3], "along": [0.2, -0.1], "off": [0.01, 0.0]}
    b = {"success": [0.0], "error": [0.1], "along": [0.15], "off": [0.08]}
    files = []
    for name, res in (("a", a), ("b", b)):
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(res))
        files.append(str(path))
    out = subprocess.run(
        [sys.executable, str(script), "--from-json", *files],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = {line.split("|")[1].strip(): line.split("|")[2].strip() for line in out.splitlines()[2:]}
    assert rows == {
        "reached the target": "1",
        "past the wall, not at the target": "1",
        "in front of the wall": "1",
    }
    bad = subprocess.run(
        [sys.executable, str(script), str(tmp_path), "--from-json", *files],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "not both" in bad.stderr


def test_escape_noise_is_held_for_the_stated_steps():
    schedule = load_script("detour_escape").noise_schedule
    rng = np.random.default_rng(0)
    white = schedule(7, 1, 3, 0.5, rng)
    assert white.shape == (7, 3) and len({tuple(r) for r in white}) == 7
    once = schedule(7, 0, 3, 0.5, rng)
    assert len({tuple(r) for r in once}) == 1
    held = schedule(10, 4, 3, 0.5, rng)
    blocks = [held[0:4], held[4:8], held[8:10]]
    assert all(len({tuple(r) for r in b}) == 1 for b in blocks)
    assert len({tuple(b[0]) for b in blocks}) == 3  # a new draw at every block
    big = schedule(20000, 1, 2, 0.37, rng)
    assert big.std(axis=0) == pytest.approx([0.37, 0.37], rel=0.05)
    with pytest.raises(ValueError, match="hold"):
        schedule(5, -1, 2, 0.5, rng)


def test_escape_script_tables_saved_numbers_and_refuses_bad_input(tmp_path):
    (tmp_path / "summary.json").write_text(json.dumps({"env_id": "aiauv_gym/AIAUVReach-v1"}))
    script = ROOT / "scripts" / "detour_escape.py"
    saved = {
        "seeds": [1, 2, 3],
        "stalled_seeds": [2, 3],
        "trials": 5,
        "warm": 150,
        "steps": 150,
        "off": 0.06,
        "rows": [{"sigma": 0.37, "hold": 1, "out": 1, "past": 0}],
    }
    (tmp_path / "saved.json").write_text(json.dumps(saved))
    out = subprocess.run(
        [sys.executable, str(script), "--from-json", str(tmp_path / "saved.json")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "2 of 3 episodes" in out and "| 0.37 | 1 (white) | 1 of 10 (10%) | 0 of 10 (0%) |" in out
    for argv, expected in (
        ([str(tmp_path), "--from-json", str(tmp_path / "saved.json")], "not both"),
        ([str(tmp_path)], "not the detour task"),
        ([str(tmp_path), "--holds", "-1"], "--holds"),
        ([str(tmp_path / "none")], "no summary.json"),
    ):
        proc = subprocess.run(
            [sys.executable, str(script), *argv], capture_output=True, text=True, timeout=300
        )
        assert proc.returncode == 2 and expected in proc.stderr, proc.stderr[-2000:]
        assert "Traceback" not in proc.stderr


def test_gsde_hyperparams_start_with_the_gaussian_runs_noise():
    """ppo_gsde.yml: gSDE on the detour, its initial action noise that of ppo.yml."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from baselines import train

    stds = {}
    for name in ("ppo", "ppo_gsde"):
        hp = train.load_hyperparams(train.HYPERPARAMS / f"{name}.yml", ID)
        kwargs = train.algo_kwargs(hp)
        env = gym.make(ID, **train.env_kwargs_of(hp))
        obs = np.array([env.reset(seed=s)[0] for s in range(8)])
        model = PPO("MlpPolicy", DummyVecEnv([lambda e=env: e]), seed=0, device="cpu", **kwargs)
        if name == "ppo_gsde":
            assert model.use_sde and model.sde_sample_freq == -1 and model.target_kl
            model.policy.reset_noise()
        obs = (obs - obs.mean(0)) / (obs.std(0) + 1e-8)  # as VecNormalize would
        dist = model.policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32))
        stds[name] = dist.distribution.stddev.detach().numpy().mean()
        env.close()
    assert stds["ppo"] == pytest.approx(np.exp(-1.0), rel=1e-3)
    assert stds["ppo_gsde"] == pytest.approx(stds["ppo"], rel=0.25)


def test_wall_frame_puts_the_start_in_front_and_the_target_past_the_wall():
    from baselines.detour import WallFrame

    env = gym.make(ID)
    for seed in range(5):
        env.reset(seed=seed)
        frame = WallFrame(env)
        along, off = frame.where()
        assert off == pytest.approx(0.0, abs=1e-12)
        assert along < 0.0 < float(frame.target @ frame.axis) - frame.wall
        centres = np.array([c for c, _ in env.unwrapped.obstacles])
        # the centres lie near one plane normal to the line (the target is up to
        # target_offset = 2 cm off the wall's own line)
        assert np.ptp(centres @ frame.axis) < 0.02
    env.close()
