import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from aiauv_gym.envs import AIAUVReachEnv, TargetPose
from aiauv_gym.envs.actions import ACTION_MODES
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError
from aiauv_gym.model.rotations import quat_multiply
from aiauv_gym.registration import ENV_IDS, register_envs
from aiauv_gym.wrappers import SafetyFilter
from baselines import LinearTaskPolicy

register_envs()
IDS = list(ENV_IDS)
REACH = IDS[0]
# The issue-8 filter (correction_penalty, set_next_input) passes check_env in every
# action mode; the filter on main before it fails check_env (wall-clock info, warm
# starts) and feeds its input back as an "inputs" action.


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ACTION_MODES)
def test_check_env_both_checkers_no_warnings(env_id, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, action_mode=mode)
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
    env = gym.make(IDS[0], render_mode="rgb_array", action_mode="inputs")
    env.reset(seed=0)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    a = np.full(15, 0.3, np.float32)
    assert np.array_equal(env.step(a)[0], clone.step(a)[0])


@pytest.mark.parametrize("mode", ["task", "task_rates"])
def test_task_mode_env_pickles_mid_episode_and_continues(mode):
    env = gym.make(IDS[0], action_mode=mode)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 6)).astype(np.float32)
    for a in actions[:10]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[10:]:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        # the clone's QPs start cold: equal to the solver's tolerance, not bit for bit
        np.testing.assert_allclose(o2, o1, rtol=1e-6, atol=1e-7)
        assert r2 == pytest.approx(r1, rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ACTION_MODES)
def test_reward_is_sum_of_terms(env_id, mode):
    env = gym.make(env_id, action_mode=mode)
    env.reset(seed=1)
    for _ in range(5):
        _, r, _, _, info = env.step(env.action_space.sample())
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
        for k, v in info["reward_terms"].items():
            assert info[f"reward_{k}"] == v
        assert info["cost"] in (0.0, 1.0)
        assert info["cost"] == float(min(info["barriers"].values()) < 0)


def test_action_scaling_without_rate_bound():
    env = AIAUVReachEnv(rate_limit=np.inf, action_mode="inputs")
    env.reset(seed=0)
    a = np.linspace(-1, 1, 15).astype(np.float32)
    *_, info = env.step(a)
    assert np.allclose(info["applied_input"], 50.0 * a.astype(np.float64))
    *_, info = env.step(np.full(15, 3.0, np.float32))  # out of the box: clipped to 1
    assert np.allclose(info["applied_input"], 50.0)


def test_rate_bound_enforced():
    env = AIAUVReachEnv(rate_limit=20.0, action_mode="inputs")  # 2 N per 0.1 s step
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


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_nan_action_raises(mode):
    env = gym.make(IDS[0], action_mode=mode)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    a[3] = np.nan
    with pytest.raises(NonFiniteError):
        env.step(a)
    with pytest.raises(InputShapeError):
        env.step(np.zeros(env.action_space.shape[0] + 1, np.float32))


def test_rgb_render_headless():
    env = gym.make(IDS[1], render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def _slices(env):
    out, start = {}, 0
    for name, size in env.unwrapped.observation_structure.items():
        out[name] = slice(start, start + size)
        start += size
    return out


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_check_env_under_the_safety_filter(mode):
    env = SafetyFilter(gym.make(REACH, action_mode=mode))
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    for _ in range(5):  # the env applies exactly the filter's input
        *_, info = env.step(env.action_space.sample())
        assert np.array_equal(info["applied_input"], info["safety"]["applied_input"])


@pytest.mark.parametrize("mode", ACTION_MODES)
def test_step_applies_scale_action_or_the_set_next_input(mode):
    """The filter's contract: scale_action is the one place an action becomes an input."""
    env = gym.make(REACH, action_mode=mode)
    base = env.unwrapped
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for k in range(6):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        u_cmd, u = base.scale_action(a)
        lo, hi = base.input_box()
        assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
        if k % 2:  # a filter's replacement input, applied once
            u = np.clip(0.5 * u, lo, hi)
            base.set_next_input(u)
        *_, info = env.step(a)
        assert np.array_equal(info["applied_input"], u)
        assert np.array_equal(base.last_input, u)


def test_input_rates_never_trigger_the_rate_clip():
    env = gym.make(REACH, action_mode="input_rates")
    base = env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    prev, reached = np.zeros(15), 0.0
    for k in range(120):  # random, bang-bang and saturating actions
        a = rng.uniform(-1, 1, 15) if k % 3 else np.sign(rng.uniform(-1, 1, 15))
        if k > 80:
            a = np.r_[np.ones(7), np.zeros(8)]  # drives the thrusts into their bound
        _, _, term, _, info = env.step(a.astype(np.float32))
        u = info["applied_input"]
        assert not info["input_clipped"]
        assert np.max(np.abs(u - prev)) <= base.du_max + 1e-9
        assert np.max(np.abs(u)) <= base.input_limit + 1e-12
        expected = np.clip(prev + base.du_max * a.astype(np.float32), -50, 50)
        assert np.allclose(u, expected, atol=1e-6)
        prev, reached = u, max(reached, float(np.max(np.abs(u))))
        if term:
            env.reset(seed=k)
            prev = np.zeros(15)
    assert reached == pytest.approx(50.0)  # the input bound is reached, the rate clip never acts


def test_inputs_mode_is_clipped_by_the_rate_bound():
    """The contrast of the rates mode: full-scale inputs are cut by the 5 N/step bound."""
    env = gym.make(REACH, action_mode="inputs")
    env.reset(seed=0)
    *_, info = env.step(np.ones(15, np.float32))
    assert info["input_clipped"] and np.allclose(info["applied_input"], 5.0)


def test_task_mode_linear_policy_reaches_the_target_safely():
    env = gym.make(REACH, action_mode="task")
    policy = LinearTaskPolicy(env)

    def act(obs):
        return policy.predict(obs)[0]

    obs, _ = env.reset(seed=1000)
    terms, costs, success_steps = {}, 0.0, 0
    for _ in range(600):
        obs, r, term, trunc, info = env.step(act(obs))
        assert not term
        costs += info["cost"]
        success_steps += info["is_success"]
        for k, v in info["reward_terms"].items():
            terms.setdefault(k, set()).add(round(v, 9))
        assert info["safety"]["correction_norm"] == pytest.approx(
            np.linalg.norm(info["safety"]["applied_input"] - info["safety"]["nominal_input"])
        )
        if trunc:
            break
    assert info["is_success"] and info["ee_position_error"] < 0.05 and success_steps > 100
    assert costs == 0.0
    # no reward term is constant over an episode run under the QP's barriers
    assert all(len(values) > 1 for values in terms.values()), terms


def test_task_mode_without_barriers_reports_no_correction():
    env = gym.make(REACH, action_mode="task", task_barriers=False)
    env.reset(seed=0)
    *_, info = env.step(np.full(6, 0.5, np.float32))
    assert "safety" not in info and info["reward_terms"]["qp_correction"] == 0.0
    assert np.array_equal(info["applied_input"], info["commanded_input"])


def test_task_setpoint_is_the_offset_in_the_base_frame():
    env = gym.make(REACH, action_mode="task")
    base = env.unwrapped
    env.reset(seed=4)
    ctx = base.context
    a = np.array([1.0, -0.5, 0.25, 0.0, 0.0, 0.0])
    p_sp, q_sp = base._actions.setpoint(a)
    assert np.allclose(ctx.base_rotation.T @ (p_sp - ctx.ee_position), 0.1 * a[:3])
    a[3:] = [0.0, 0.0, 1.0]  # 0.2 rad about the base z axis
    _, q_sp = base._actions.setpoint(a)
    from aiauv_gym.model.rotations import rot_to_quat

    q_e = rot_to_quat(ctx.ee_rotation)
    dq = quat_multiply(q_sp, q_e * np.array([1, -1, -1, -1]))  # q_sp q_e^*
    angle = 2 * math.atan2(np.linalg.norm(dq[1:]), abs(dq[0]))
    assert angle == pytest.approx(0.2)
    assert np.allclose(np.sign(dq[0]) * dq[1:] / np.linalg.norm(dq[1:]), ctx.base_rotation[:, 2])


def _yawed(x, target, obstacle, psi):
    """The scene turned by psi about the world z axis through the origin."""
    c, s = math.cos(psi), math.sin(psi)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    qz = np.array([math.cos(psi / 2), 0, 0, math.sin(psi / 2)])
    x = x.copy()
    x[:3] = rz @ x[:3]
    x[3:7] = quat_multiply(qz, x[3:7])
    t = TargetPose(rz @ target.position, quat_multiply(qz, target.quaternion))
    return x, t, [(rz @ obstacle[0], obstacle[1])]


@pytest.mark.parametrize("mode", ["inputs", "task"])
def test_observation_and_reward_do_not_depend_on_the_world_yaw(mode):
    """Errors in the base frame: a yawed copy of the scene gives the same observations."""
    env = gym.make(REACH, action_mode=mode)
    base = env.unwrapped
    env.reset(seed=5)
    x, target, obstacle = base.state, base.target, base.obstacles[0]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (8, *env.action_space.shape)).astype(np.float32)
    runs = []
    for psi in (0.0, 1.1):
        xs, ts, obs_list = _yawed(x, target, obstacle, psi)
        obs, _ = env.reset(seed=5, options={"state": xs, "target": ts, "obstacles": obs_list})
        out = [obs]
        for a in actions:
            obs, r, *_ = env.step(a)
            out += [obs, np.array([r], np.float32)]
        runs.append(np.concatenate(out))
    diff = np.abs(runs[0] - runs[1]).reshape(-1)
    n = env.observation_space.shape[0]
    prev = _slices(env)["previous_input"]
    # the previous input (/ 50 N) is excluded: the task QP is ill-conditioned in the thrust
    # directions (issue 9), its solution moves by up to 0.03 N with the round-off of the turn
    is_input = np.zeros(n + 1, bool)
    is_input[prev] = True
    mask = np.r_[is_input[:n], np.tile(is_input, len(actions))]
    assert np.max(diff[~mask]) < 2e-4, (np.argmax(diff * ~mask), np.max(diff[~mask]))
    assert np.max(diff[mask]) < 2e-3


def test_progress_term_telescopes_and_tracking_terms_are_bounded():
    env = gym.make(REACH, action_mode="task")
    base = env.unwrapped
    env.reset(seed=3)
    phi0 = base._potential()
    total = 0.0
    rng = np.random.default_rng(0)
    for _ in range(40):
        *_, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        t = info["reward_terms"]
        total += t["progress"]
        assert 0.0 <= t["position"] <= base.w_position
        assert 0.0 <= t["precision"] <= base.w_precision
        assert 0.0 <= t["attitude"] <= base.w_attitude
        assert -base.w_effort <= t["effort"] <= 0.0 and -base.w_rate <= t["rate"] <= 0.0
    # potential-based (gamma = 1): the episode's progress is Phi(s_T) - Phi(s_0)
    assert total == pytest.approx(base._potential() - phi0, abs=1e-9)


def test_task_rates_setpoint_persists_moves_by_the_rate_and_stays_on_the_leash():
    env = gym.make(REACH, action_mode="task_rates")
    base = env.unwrapped
    env.reset(seed=2)
    p0 = base.context.ee_position.copy()
    *_, info = env.step(np.zeros(6, np.float32))
    assert np.allclose(info["task"]["setpoint_position"], p0, atol=1e-12)  # a = 0 holds it
    step = base._actions.position_step
    a = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)
    before = info["task"]["setpoint_position"]
    r_b = base.feedback_context.base_rotation
    *_, info = env.step(a)
    assert np.allclose(info["task"]["setpoint_position"] - before, step * r_b[:, 0], atol=1e-12)
    leash = base._actions.leash[0]
    for _ in range(60):
        *_, info = env.step(a)
        ee = base.feedback_context.ee_position  # the leash holds at the step's start
        gap = np.linalg.norm(info["task"]["setpoint_position"] - ee)
        assert gap <= leash + 0.05  # the EE moved during the step, by less than 5 cm
    # the end-effector followed: the set-point went farther than the leash alone allows
    assert np.linalg.norm(info["task"]["setpoint_position"] - p0) > 1.5 * leash


def test_observation_blocks_select_the_named_entries_of_the_full_observation():
    names = ["ee_position_error", "setpoint_attitude_error", "joint_angles"]
    full = gym.make(REACH, action_mode="task_rates")
    part = gym.make(REACH, action_mode="task_rates", observation_blocks=names)
    structure = full.unwrapped.observation_structure
    assert list(part.unwrapped.observation_structure) == [n for n in structure if n in names]
    index, start = [], 0
    for name, size in structure.items():
        if name in names:
            index.extend(range(start, start + size))
        start += size
    o_full, _ = full.reset(seed=5)
    o_part, _ = part.reset(seed=5)
    assert part.observation_space.shape == (len(index),)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert np.array_equal(o_part, o_full[index])
        a = rng.uniform(-1, 1, 6).astype(np.float32)
        o_full, *_ = full.step(a)
        o_part, *_ = part.step(a)
    with pytest.raises(ConfigurationError, match="setpoint_position_error"):
        gym.make(REACH, action_mode="task", observation_blocks=["setpoint_position_error"])


def test_task_rates_linear_policy_reaches_the_target_safely():
    env = gym.make(REACH, action_mode="task_rates")
    policy = LinearTaskPolicy(env)
    obs, _ = env.reset(seed=1000)
    cost = 0.0
    for _ in range(600):
        obs, r, term, trunc, info = env.step(policy.predict(obs)[0])
        assert not term
        cost += info["cost"]
    assert info["is_success"] and cost == 0.0


def test_bad_action_mode_and_task_kwargs_raise():
    with pytest.raises(ConfigurationError):
        gym.make(REACH, action_mode="torques")
    with pytest.raises(ConfigurationError):
        gym.make(REACH, action_mode="task", task_position_step=0.0)
    with pytest.raises(ConfigurationError):
        gym.make(REACH, action_mode="input_rates", rate_limit=np.inf)
    with pytest.raises(ConfigurationError):
        gym.make(REACH, progress_scale=-1.0)


def test_the_v0_ids_are_deprecated_in_favour_of_v1():
    for name in ("AIAUVReach", "AIAUVStationKeeping"):
        with pytest.raises(gym.error.DeprecatedEnv, match=f"aiauv_gym/{name}-v1"):
            gym.make(f"aiauv_gym/{name}-v0")
