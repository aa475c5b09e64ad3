"""The decoupled baseline: kinematic task priority, velocity loop, bounded allocation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import reach_with_reference_policy

from aiauv_gym.control.context import build_context
from aiauv_gym.control.controller import thesis_tasks
from aiauv_gym.control.decoupled import (
    DecoupledController,
    allocation_box,
    decoupled_controller,
    null_projector,
)
from aiauv_gym.control.hierarchy import HierarchicalQP, LevelShape
from aiauv_gym.control.reference import PoseReference
from aiauv_gym.errors import ConfigurationError, ParameterError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.rotations import attitude_error_quaternion, rot_to_quat
from aiauv_gym.scenario.cli import main as scenario_main
from aiauv_gym.scenario.config import ScenarioConfig
from aiauv_gym.scenario.runner import make_controller

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model() -> AIAUV:
    return AIAUV()


@pytest.fixture(scope="module")
def cfg() -> ScenarioConfig:
    return ScenarioConfig.load(None)


def _controller(model: AIAUV, cfg: ScenarioConfig, **kwargs) -> DecoupledController:
    tasks = thesis_tasks(model, cfg.obstacle_list, cfg.gains)
    ctrl = decoupled_controller(model, tasks, control_period=cfg.control_period, **kwargs)
    ctrl.task("base_position").set_reference(cfg.base_target(model))
    return ctrl


def _aim(ctrl: DecoupledController, position: np.ndarray, quaternion: np.ndarray) -> None:
    ctrl.task("ee_position").set_reference(position)
    ctrl.task("ee_attitude").set_reference(quaternion)


def test_tracks_a_reachable_setpoint_when_unsaturated(model, cfg):
    """From the packaged start to the first (reachable) set-point in the packaged box.

    The set-point is approached along the scenario's reference model (5.72) for 100 s
    (its lag is then below 1 mm). Input limit 50 N and rate bound 0.1 per step: the
    allocation is never saturated, B u meets tau_cmd, the end-effector stays within
    1 mm of p_d(t) and ends on the set-point.
    """
    ctrl = _controller(model, cfg, u_max=cfg.u_max, du_max=cfg.du_max)
    sp = cfg.setpoints(model)[0]
    x = cfg.initial_vector(model)
    dt = cfg.control_period
    pose = model.end_effector_pose(x[: model.n_config])
    assert np.linalg.norm(pose[:3, 3] - sp.position) > 0.1  # a real motion, not a hold
    ref = PoseReference(cfg.reference["damping"], cfg.reference["natural_frequency"])
    target = ref.reset(pose[:3, 3], rot_to_quat(pose[:3, :3]))
    for k in range(int(100.0 / dt)):
        ctrl.task("ee_position").set_reference(
            target.position, target.velocity, target.acceleration
        )
        ctrl.task("ee_attitude").set_reference(
            target.quaternion, target.angular_velocity, target.angular_acceleration
        )
        step = ctrl.compute(x, k * dt)
        assert not step.qp.saturated, f"saturated at t = {k * dt:.2f} s"
        assert step.qp.allocation_error < 1e-3 * (1.0 + np.linalg.norm(step.qp.tau_cmd))
        assert np.linalg.norm(step.context.ee_position - target.position) < 1e-3
        assert min(step.barrier_values.values()) >= 0.0
        x = model.step(x, step.u, dt)
        target = ref.step(sp.position, sp.quaternion, dt)
    pose = model.end_effector_pose(x[: model.n_config])
    assert np.linalg.norm(pose[:3, 3] - sp.position) < 2e-3
    q_err = attitude_error_quaternion(sp.quaternion, pose[:3, :3])
    assert np.linalg.norm(q_err[1:]) < 2e-3


@pytest.mark.parametrize("allocation", ["lsq", "saturate"])
def test_allocation_stays_in_the_input_box_and_rate_bound(model, cfg, allocation):
    """Under saturation (2 N inputs, rate 0.1 per step, a far target) every step's input.

    The far target makes the velocity loop ask for more than the box allows (the
    test checks that it does); every input stays within |u| <= u_max and
    |u - u_prev| <= du_max nonetheless.
    """
    u_max, du_max = 2.0, 0.1
    ctrl = _controller(model, cfg, u_max=u_max, du_max=du_max, allocation=allocation)
    x = cfg.initial_vector(model)
    pose = model.end_effector_pose(x[: model.n_config])
    _aim(ctrl, pose[:3, 3] + np.array([0.4, -0.3, 0.2]), rot_to_quat(pose[:3, :3]))
    u_prev = np.zeros(model.n_inputs)
    hqp = HierarchicalQP(model.n_inputs, [LevelShape(1, 0)], u_max, du_max)
    saturated = 0
    for k in range(300):
        step = ctrl.compute(x, k * cfg.control_period)
        u = step.u
        assert np.all(np.abs(u) <= u_max + 1e-12)
        assert np.all(np.abs(u - u_prev) <= du_max + 1e-12)
        lo, hi = allocation_box(u_prev, u_max, du_max)
        np.testing.assert_array_equal(step.qp.lower, lo)
        # the same box as the unified controllers' QPs
        np.testing.assert_array_equal(np.stack([lo, hi]), np.stack(hqp.box(u_prev)))
        assert np.all(u >= lo) and np.all(u <= hi)
        saturated += step.qp.saturated
        u_prev = u
        x = model.step(x, u, cfg.control_period)
    assert saturated > 0


@pytest.mark.parametrize("allocation", ["lsq", "saturate"])
def test_allocation_is_exact_inside_the_box_and_bounded_outside(model, cfg, allocation):
    """tau_cmd = B u* with u* inside the box is met; a huge tau_cmd gives u on the box."""
    exact = 0
    ctrl = _controller(
        model,
        cfg,
        u_max=5.0,
        du_max=1.0,
        allocation=allocation,
        allocation_weighting="force",
        allocation_regularization=1e-12,
    )
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = cfg.initial_vector(model)
        x[7 : model.n_config] += rng.uniform(-0.3, 0.3, model.n_joints)
        B = build_context(model, x).terms.B
        u_prev = rng.uniform(-4.0, 4.0, model.n_inputs)
        lo, hi = allocation_box(u_prev, 5.0, 1.0)
        u_star = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))
        tau = B @ u_star
        u, sat, _, _ = ctrl.allocate(B, tau, u_prev)
        # lsq: any u* inside the box is a solution; saturate: the minimum-norm one,
        # exact whenever it needed no clipping
        if allocation == "lsq" or not sat:
            assert np.linalg.norm(B @ u - tau) < 1e-5 * (1 + np.linalg.norm(tau))
            exact += 1
        u, sat, _, _ = ctrl.allocate(B, 1e4 * rng.normal(size=B.shape[0]), u_prev)
        assert sat and np.all(u >= lo) and np.all(u <= hi)
    assert exact > 0


def test_kinematic_layer_keeps_the_priority_of_level_one(model, cfg):
    """With no set-based task active, zeta_ref meets level 1 exactly; level 2 stays out.

    Level 1's task velocity is met whatever level 2 asks (its reference moved far
    away), and the level-2 contribution lies in the null space of level 1.
    """
    rng = np.random.default_rng(7)
    for projection in ("sr", "exact"):
        ctrl = _controller(model, cfg, damping=0.0, projection=projection)
        x = cfg.initial_vector(model)
        x[model.n_config :] = rng.normal(scale=0.02, size=model.n_dof)
        ctx = build_context(model, x)
        sp = cfg.setpoints(model)[1]
        _aim(ctrl, sp.position, sp.quaternion)
        rows, _ = ctrl._task_rows(ctx)
        zeta, _, active = ctrl.kinematic_reference(ctx)
        assert active == ()
        (J1, xd1), (J2, _) = rows
        np.testing.assert_allclose(J1 @ zeta, xd1, atol=1e-9 * (1 + np.abs(xd1).max()))
        ctrl.task("base_position").set_reference(cfg.base_target(model) + [3.0, -2.0, 1.0])
        zeta_far, _, _ = ctrl.kinematic_reference(ctx)
        np.testing.assert_allclose(J1 @ zeta_far, xd1, atol=1e-9 * (1 + np.abs(xd1).max()))
        diff = zeta_far - zeta
        assert np.linalg.norm(diff) > 1e-3  # level 2 did change something
        np.testing.assert_allclose(null_projector(J1) @ diff, diff, atol=1e-9)


def test_set_based_tasks_never_push_an_active_barrier_further(model, cfg):
    """Every barrier inside the activation buffer: active (held) or not decreased by zeta_ref.

    Joints placed 0.02 rad inside their upper limits with the end-effector pulled
    towards those limits: the joint-limit barriers that the tasks would violate
    become equality tasks ``J_h zeta = k_s (h_act - h)`` on top.
    """
    ctrl = _controller(model, cfg, damping=0.0)
    x = cfg.initial_vector(model)
    lim = np.asarray(model.params.joint_limits)
    x[7 : model.n_config] = lim[:, 1] - 0.02
    ctx = build_context(model, x)
    pose = model.end_effector_pose(x[: model.n_config])
    _aim(ctrl, pose[:3, 3] + np.array([0.5, 0.5, 0.0]), rot_to_quat(pose[:3, :3]))
    zeta, _, active = ctrl.kinematic_reference(ctx)
    assert active, "the test should activate some set-based task"
    for b in ctrl.barriers:
        out = b.output(ctx)
        for i, name in enumerate(b.names):
            if out.h[i] > ctrl.set_activation:
                continue
            rate = float(out.jacobian[i] @ zeta)
            if name in active:
                want = ctrl.set_gain * (ctrl.set_activation - out.h[i])
                assert rate == pytest.approx(want, abs=1e-8)
            else:
                assert rate >= 0.0


def test_bad_arguments_raise(model, cfg):
    tasks = thesis_tasks(model, cfg.obstacle_list, cfg.gains)
    with pytest.raises(ConfigurationError, match="allocation"):
        decoupled_controller(model, tasks, allocation="clip")
    with pytest.raises(ConfigurationError, match="projection"):
        decoupled_controller(model, tasks, projection="none")
    with pytest.raises(ParameterError, match="du_max"):
        decoupled_controller(model, tasks, du_max=0.0)
    with pytest.raises(ParameterError, match="velocity_gain"):
        decoupled_controller(model, tasks, velocity_gain=float("nan"))
    with pytest.raises(ConfigurationError, match="unknown tasks"):
        decoupled_controller(model, tasks, task_gains={"elbow": 1.0})
    with pytest.raises(ConfigurationError, match="EqualityTask"):
        DecoupledController(model, [[tasks.barriers[0]]])


def test_scenario_cli_all_runs_three_controllers(tmp_path):
    """``--controller all`` adds the decoupled baseline and its allocation metrics."""
    assert (
        scenario_main(
            ["--controller", "all", "--duration", "0.5", "--out", str(tmp_path), "--no-progress"]
        )
        == 0
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert list(metrics) == ["hierarchical", "n_task", "decoupled"]
    assert metrics["decoupled"]["allocation_error"]["max"] >= 0.0
    assert metrics["hierarchical"]["allocation_error"] is None
    for m in metrics.values():
        assert 0.0 <= m["input_box_active_fraction"] <= 1.0


def test_reference_policy_decoupled_reaches_near_target():
    reach_with_reference_policy("decoupled", check_action_bound=True)


def test_comparison_table_in_the_docs_is_the_scripts():
    """docs/controller.md's decoupled table is what the script makes of its JSON."""
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "decoupled_comparison.py"), "--check"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr


def test_config_key_decoupled_reaches_the_controller(model):
    """The scenario config's ``decoupled`` options are checked and handed on."""
    cfg = ScenarioConfig.load(None, decoupled={"projection": "exact", "velocity_gain": 2.0})
    ctrl = make_controller("decoupled", model, cfg)
    assert isinstance(ctrl, DecoupledController)
    assert ctrl.projection == "exact" and ctrl.velocity_gain == 2.0
    assert ctrl.u_max == cfg.u_max and ctrl.du_max == cfg.du_max
    with pytest.raises(ConfigurationError, match=r"decoupled\.projection"):
        ScenarioConfig.load(None, decoupled={"projection": "svd"})
    with pytest.raises(ConfigurationError, match="unknown key"):
        ScenarioConfig.load(None, decoupled={"gain": 1.0})
    with pytest.raises(ConfigurationError, match=r"decoupled\.set_gain"):
        ScenarioConfig.load(None, decoupled={"set_gain": -1.0})
