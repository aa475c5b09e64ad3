"""Tests of the CLF-ECBF controllers and the thesis scenario (issue 3).

Strict priority on random states, barriers along closed loops, the scenario's
metrics contract and CLI, the fast QP path against cvxpy, configuration errors and
the fallback ladder. The full 400-s scenario is marked slow.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aiauv_gym.control import hierarchy as hq
from aiauv_gym.control.barriers import Barrier, BarrierOutput
from aiauv_gym.control.controller import (
    CLFECBFController,
    hierarchical_controller,
    n_task_controller,
    thesis_tasks,
)
from aiauv_gym.control.hierarchy import HierarchicalQP, Level
from aiauv_gym.control.qp import solve_with_cvxpy
from aiauv_gym.control.reference import PoseReference
from aiauv_gym.control.tasks import EqualityTask
from aiauv_gym.errors import ConfigurationError, InputShapeError, NonFiniteError, QPError
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model.actuation import actuation_index_kernel
from aiauv_gym.model.rotations import quat_multiply, rot_to_quat
from aiauv_gym.scenario import ScenarioConfig, compute_metrics, run_scenario
from aiauv_gym.scenario.cli import main as scenario_main
from aiauv_gym.scenario.ensemble import run_ensemble

THETA0 = np.array([np.pi / 6, 0.0] * 4)
BASE0 = np.array([1.43, 2.2, -10.0])
OBSTACLE = ([2.5, 0.5, -10.0], 0.3)  # the thesis's; >= 3 m from the start
BARRIER_TOL = 1e-6


@pytest.fixture(scope="module")
def eelume() -> AIAUV:
    return AIAUV(VehicleParams.eelume())


@pytest.fixture(scope="module")
def short_runs() -> dict:
    """20-s scenario runs of both controllers (logs and metrics), shared by two tests."""
    cfg = ScenarioConfig.load(duration=20.0)
    out = {}
    for name in ("hierarchical", "n_task"):
        log = run_scenario(cfg, name, progress=False)
        out[name] = (log, compute_metrics(log, cfg))
    return {"cfg": cfg, "runs": out}


def small_rotation(rng: np.random.Generator, scale: float) -> np.ndarray:
    """A unit quaternion of a random rotation of about ``scale`` [rad]."""
    axis = rng.normal(size=3)
    angle = scale * rng.normal()
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis / np.linalg.norm(axis)]


def safe_random_state(model: AIAUV, rng: np.random.Generator) -> np.ndarray:
    """Joints near THETA0 with sigma_b > 0.12, small velocities, base near BASE0."""
    while True:
        theta = THETA0 + 0.06 * rng.normal(size=8)
        if actuation_index_kernel(model._pk, theta)[0] > 0.12:
            break
    zeta = np.r_[0.05 * rng.normal(size=6), 0.05 * rng.normal(size=8)]
    p = BASE0 + 0.1 * rng.normal(size=3)
    return model.initial_state(p=p, q=small_rotation(rng, 0.1), theta=theta, zeta=zeta)


def set_random_references(tasks, model: AIAUV, x: np.ndarray, rng: np.random.Generator) -> None:
    """References within ~0.1 m / 0.1 rad of where the end-effector and base are."""
    pose = model.end_effector_pose(x[: model.n_config])
    tasks.ee_position.set_reference(
        pose[:3, 3] + 0.1 * rng.normal(size=3), 0.02 * rng.normal(size=3)
    )
    q = quat_multiply(rot_to_quat(pose[:3, :3]), small_rotation(rng, 0.1))
    tasks.ee_attitude.set_reference(q, 0.02 * rng.normal(size=3))
    tasks.base_position.set_reference(x[:3] + 0.1 * rng.normal(size=3))


def level_rows(level: list, ctx) -> tuple[list, list]:
    """Rebuild a level's CLF rows and barrier rows from its items at ``ctx``."""
    clf = [item.clf_row(ctx) for item in level if isinstance(item, EqualityTask)]
    bars = [row for item in level if isinstance(item, Barrier) for row in item.rows(ctx)]
    return clf, bars


def level_task_rows(level: list, ctx) -> np.ndarray:
    """The stacked input matrices A_i of a level's equality tasks at ``ctx``."""
    return np.vstack([item.io_terms(ctx).A for item in level if isinstance(item, EqualityTask)])


# --------------------------------------------------------------- strict priority
@pytest.mark.parametrize(
    ("preserve", "carry"), [("clf", "value"), ("outputs", "value"), ("outputs", "bound")]
)
def test_second_level_never_worsens_first_level_rows(eelume, preserve, carry):
    """L_gV_i u2 <= L_gV_i u1 for every level-1 CLF row, a_k u2 >= a_k u1 for its barriers
    (``carry_barriers="value"``, (3.64)) or a_k u2 >= min(b_k, a_k u1) (``"bound"``);
    with ``preserve="outputs"`` also A_i u2 = A_i u1 for the level-1 tasks' outputs.

    Tolerance per row: 1e-6 (1 + |a u1|) for the solver, plus ||a||_1 times the final
    clip of the level-2 answer into the input box (the hierarchy clips u2, which the
    QP met only to the solver's box tolerance; asserted <= 1e-6 (1 + u_max)).
    """
    rng = np.random.default_rng(3)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    # A wide rate bound: with the default 0.1 per step level 1 uses up the box and
    # level 2 has nothing left to move.
    ctrl = hierarchical_controller(
        eelume, tasks, du_max=20.0, preserve=preserve, carry_barriers=carry
    )
    output_gap = 0.0
    m = eelume.n_inputs
    nominal, changed, n_states = 0, 0, 60
    for _ in range(n_states):
        x = safe_random_state(eelume, rng)
        set_random_references(tasks, eelume, x, rng)
        # A base set-point a metre off, so that level 2 has something to pursue.
        tasks.base_position.set_reference(x[:3] + rng.normal(size=3))
        ctrl.reset()
        step = ctrl.compute(x)
        if step.qp.rung != 0:
            continue
        nominal += 1
        u1 = np.clip(step.qp.levels[0].z[:m], *ctrl.qp.box(np.zeros(m)))
        u2 = step.u
        clip = float(np.abs(u2 - step.qp.levels[1].z[:m]).max())
        assert clip <= 1e-6 * (1.0 + ctrl.u_max)
        changed += np.linalg.norm(u2 - u1) > 1e-4 * (1 + np.linalg.norm(u1))
        clf, bars = level_rows(ctrl.levels[0], step.context)
        assert len(clf) == 2 and len(bars) == sum(b.size for b in tasks.barriers)
        for row in clf:
            a_u1 = row.a @ u1
            tol = 1e-6 * (1 + abs(a_u1)) + np.abs(row.a).sum() * clip
            assert row.a @ u2 <= a_u1 + tol, row.name
        for row in bars:
            a_u1 = row.a @ u1
            tol = 1e-6 * (1 + abs(a_u1)) + np.abs(row.a).sum() * clip
            floor = a_u1 if carry == "value" else min(row.b, a_u1)
            assert row.a @ u2 >= floor - tol - 1e-6 * abs(floor), row.name
            assert row.a @ u2 >= row.b - tol - 1e-6 * abs(row.b), row.name
        A1 = level_task_rows(ctrl.levels[0], step.context)
        tol = 1e-6 * (1 + np.abs(A1 @ u1)) + np.abs(A1).sum(1) * clip + ctrl.qp.output_tol
        gap = np.abs(A1 @ (u2 - u1)) / tol
        output_gap = max(output_gap, float(gap.max()))
    if preserve == "outputs":
        assert output_gap <= 1.0  # every level-1 output acceleration kept, to tolerance
    else:
        assert output_gap > 1e3  # the scalar CLF rows leave level 2 free to turn them
    assert nominal >= 0.9 * n_states
    # Level 2 really moves the input (else the property above would be vacuous). With
    # the outputs kept too it moves less often: 6 output rows and every level-1 barrier
    # row carried at its level-1 value (3.64) leave it a pointed cone at most states.
    assert changed >= (0.5 * nominal if preserve == "clf" else 5)


# ------------------------------------------------------ closed loop, 3-link vehicle
def three_link_full_thrust() -> VehicleParams:
    """The 3-link, 2-joint vehicle with seven thrusters (x, y, z on the middle link;
    y, z on the tail and the head) instead of the stock sway + heave pair."""
    ex, ey, ez = np.eye(3)
    return VehicleParams.three_link(
        thruster_links=[0, 0, 1, 1, 1, 2, 2],
        thruster_directions=[ey, ez, ex, ey, ez, ey, ez],
        thruster_positions=[[0.3, 0, 0]] * 2 + [[0.25, 0, 0]] * 3 + [[0.2, 0, 0]] * 2,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_three_link_closed_loop_keeps_barriers_and_reaches_target(seed):
    """Barriers stay >= 0 at every step while the end-effector goes around an obstacle.

    Vehicle: the stock ``VehicleParams.three_link()`` has two thrusters (sway on the
    middle link, heave on the head). Its end-effector position input-output matrix
    A (3 x 4) has a smallest singular value of about 0.01 (it cannot push the
    end-effector along the body: no surge thruster, and a joint rotation moves it
    sideways), and in closed loop its end-effector position task, alone or with
    the base task, diverged within 10-20 s (the base drifts metres, the joints run
    into their limits). So this test keeps the 3-link, 2-joint geometry and gives it
    seven thrusters (:func:`three_link_full_thrust`), which makes the thesis's full
    task set trackable: level 1 = obstacle and joint-limit barriers + end-effector
    position and attitude, level 2 = base position + joint-velocity regulation of
    joint 1 (:func:`hierarchical_controller`). The actuation-index barrier is off
    (``actuation_barrier=False``): its sigma_b = det(B B^T) is meant for the
    default vehicle's thruster layout.

    Target: a pose reachable with the base held (forward kinematics at random
    joint angles), filtered by the thesis's reference model; the obstacle (radius
    0.04 m + 0.02 m margin) sits near the middle of the straight start-goal segment,
    which therefore crosses it (checked).
    """
    rng = np.random.default_rng(seed)
    model = AIAUV(three_link_full_thrust())
    theta0 = np.array([0.3, 0.2])
    x = model.initial_state(theta=theta0)
    pose0 = model.end_effector_pose(x[: model.n_config])
    p0 = pose0[:3, 3]
    goal_pose = model.end_effector_pose(
        model.initial_state(theta=theta0 + rng.uniform(-0.5, 0.5, 2))[: model.n_config]
    )
    goal, q_goal = goal_pose[:3, 3], rot_to_quat(goal_pose[:3, :3])
    center = 0.5 * (p0 + goal) + 0.02 * rng.normal(size=3)
    tasks = thesis_tasks(model, [(center, 0.04)], actuation_barrier=False)
    clearance = tasks.barriers[0].clearance
    segment = p0 + np.linspace(0.0, 1.0, 201)[:, None] * (goal - p0)
    assert np.linalg.norm(segment - center, axis=1).min() < clearance  # straight path hits it

    ctrl = hierarchical_controller(model, tasks, du_max=1.0)
    ctrl.check_initial_state(x)
    tasks.base_position.set_reference(x[:3])
    ref = PoseReference(1.0, 0.3)
    target = ref.reset(p0, rot_to_quat(pose0[:3, :3]))
    dt, steps = 0.05, 500
    errors, h_min, obstacle_min = [], np.inf, np.inf
    for k in range(steps):
        tasks.ee_position.set_reference(target.position, target.velocity, target.acceleration)
        tasks.ee_attitude.set_reference(
            target.quaternion, target.angular_velocity, target.angular_acceleration
        )
        step = ctrl.compute(x, k * dt)
        h_min = min(h_min, min(step.barrier_values.values()))
        obstacle_min = min(obstacle_min, step.barrier_values["obstacle1"])
        errors.append(np.linalg.norm(step.context.ee_position - goal))
        assert step.qp.rung == 0, step.qp.message
        x = model.step(x, step.u, dt)
        target = ref.step(goal, q_goal, dt)
    assert h_min >= -BARRIER_TOL
    assert obstacle_min < 0.02  # the obstacle barrier was active on the way
    assert errors[-1] < errors[0] / 5.0


# -------------------------------------------------------------- short scenario run
CONTRACT_KEYS = {
    "min_barrier": dict,
    "ee_tracking_error_end_of_segment": list,
    "ee_attitude_tracking_error_end_of_segment": list,
    "reference_lag_end_of_segment": list,
    "claims": dict,
    "compile_time_s": float,
    "internal_force_max": float,
    "rate_bound_active_fraction": float,
    "ee_position_error_end_of_segment": list,
    "ee_attitude_error_end_of_segment": list,
    "segment_reachable": list,
    "ee_position_error_max_380_400": (float, type(None)),
    "base_position_error_max_380_400": (float, type(None)),
    "solve_time_ms": dict,
    "fallbacks": dict,
    "wall_time_s": float,
}


def check_contract(metrics: dict, n_segments: int) -> None:
    for key, kind in CONTRACT_KEYS.items():
        assert isinstance(metrics[key], kind), key
    for key in (
        "ee_position_error_end_of_segment",
        "ee_attitude_error_end_of_segment",
        "ee_tracking_error_end_of_segment",
        "reference_lag_end_of_segment",
    ):
        assert len(metrics[key]) == n_segments
        assert all(v is None or (isinstance(v, float) and v >= 0) for v in metrics[key])
    assert len(metrics["segment_reachable"]) == n_segments
    assert all(isinstance(v, bool) for v in metrics["segment_reachable"])
    times = metrics["solve_time_ms"]
    assert set(times) >= {"median", "p95", "max"}
    assert 0 < times["median"] <= times["p95"] <= times["max"]
    assert all(isinstance(v, float) for v in metrics["min_barrier"].values())
    assert metrics["wall_time_s"] > 0


def test_short_scenario_metrics_contract_and_safety(short_runs):
    cfg = short_runs["cfg"]
    for name, (log, metrics) in short_runs["runs"].items():
        check_contract(metrics, len(cfg.segments))
        assert metrics["segment_reachable"] == [bool(s["reachable"]) for s in cfg.segments]
        assert set(metrics["min_barrier"]) >= {"obstacle1", "actuation_index", "joint_limits"}
        assert min(metrics["min_barrier"].values()) >= -BARRIER_TOL, name
        assert np.all(log.barriers >= -BARRIER_TOL), name
        assert metrics["fallbacks"] == {"0": cfg.n_steps}, name
        # No window of a 20-s run is complete: every per-segment value is None.
        assert metrics["ee_position_error_end_of_segment"] == [None] * len(cfg.segments)
        assert metrics["ee_position_error_max_380_400"] is None
        assert np.all(np.isfinite(log.u)) and np.all(np.abs(log.u) <= cfg.u_max + 1e-9)
        assert np.all(np.abs(np.diff(log.u, axis=0)) <= cfg.du_max + 1e-6)
        # Converging toward the first set-point along the reference trajectory p_d(t):
        # the end-effector stays within 1 cm of p_d while p_d closes in on the set-point.
        err = np.linalg.norm(log.ee_position - log.setpoint_position, axis=1)
        trk = np.linalg.norm(log.ee_position - log.ref_position, axis=1)
        lag = np.linalg.norm(log.ref_position - log.setpoint_position, axis=1)
        assert trk.max() < 0.01, (name, trk.max())
        assert lag[-1] < 0.7 * lag[0] and err[-1] < 0.7 * err[0], name
        assert np.all(err <= lag + trk + 1e-12)


def test_cli_writes_metrics_and_figures(tmp_path):
    out = tmp_path / "run"
    assert scenario_main(["--duration", "5", "--out", str(out), "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"hierarchical", "n_task"}
    n_segments = len(ScenarioConfig.load().segments)
    for name, m in metrics.items():
        check_contract(m, n_segments)
        for fig in (f"overview_{name}.png", f"path3d_{name}.png", f"inputs_{name}.png"):
            assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig
        assert (out / f"log_{name}.npz").stat().st_size > 0


# ------------------------------------------------------------ full scenario (slow)
def check_headline_claims(name: str, m: dict) -> None:
    """The README's claims for one 400-s run (the same as ``metrics["claims"]``)."""
    assert min(m["min_barrier"].values()) >= -BARRIER_TOL, (name, m["min_barrier"])
    reach = m["segment_reachable"]
    assert sum(reach) == 6 and len(reach) == 8
    for seg, ok in enumerate(reach):
        if ok:  # tracked: within 1 cm of the reference trajectory p_d(t) at segment end
            assert m["ee_tracking_error_end_of_segment"][seg] < 0.01, (name, seg)
            assert m["ee_attitude_tracking_error_end_of_segment"][seg] < 0.01, (name, seg)
            # and the rest of the distance to the set-point is the reference's own lag
            lag = m["reference_lag_end_of_segment"][seg]
            pos = m["ee_position_error_end_of_segment"][seg]
            assert pos <= lag + m["ee_tracking_error_end_of_segment"][seg] + 1e-12
    assert sum(v for k, v in m["fallbacks"].items() if k != "0") == 0, name
    # Strict priority: the base absorbs the unreachable set-point, the EE does not
    # (< 1 mm); the N-task controller shows the compromise (well above 1 mm).
    if name == "hierarchical":
        assert m["ee_position_error_max_380_400"] < 1e-3, m["ee_position_error_max_380_400"]
        assert m["base_position_error_max_380_400"] > 0.1
        # level 2 holds the base while the tasks are compatible (carry_barriers="bound")
        assert m["base_position_error_max_reachable"] <= 0.05, m[
            "base_position_error_max_reachable"
        ]
    else:
        assert m["ee_position_error_max_380_400"] > 1e-2
    assert all(m["claims"].values()), (name, m["claims"])


# ------------------------------------------------------------ full scenario (slow)
@pytest.mark.slow
def test_full_thesis_scenario():
    """The main job's claims on the packaged start, both controllers (CI runs this)."""
    cfg = ScenarioConfig.load()
    for name in ("hierarchical", "n_task"):
        log = run_scenario(cfg, name, progress=False)
        check_headline_claims(name, compute_metrics(log, cfg))
        assert np.all(np.abs(np.diff(log.u, axis=0)) <= cfg.du_max + 1e-9)


@pytest.mark.slow
def test_full_thesis_scenario_ensemble():
    """The same claims from 8 perturbed starts (base +-1 mm, joints +-1e-3 rad) (CI runs this)."""
    cfg = ScenarioConfig.load()
    runs = run_ensemble(cfg, ["hierarchical", "n_task"], n=8, seed=1, jobs=2)
    for name, ms in runs.items():
        assert len(ms) == 9
        for m in ms:
            check_headline_claims(name, m)


# ----------------------------------------------------------- fast path vs cvxpy
def oracle_level(rows, carried_rows, objective, hqp: HierarchicalQP, u_above):
    """A level's QP assembled as the hierarchy does (``_assemble``), solved by cvxpy.

    ``carried_rows``/``u_above``: the level above and its (clipped) solution, whose
    rows are carried as ``G u <= G u_above + tau`` (3.63)-(3.64); None for level 1.
    """
    m = hqp.m
    lo, hi = hqp.box(np.zeros(m))
    box = hq._Box(lo, hi, -hqp.u_max, hqp.u_max)
    if carried_rows is None:
        G, h = np.zeros((0, m)), np.zeros(0)
    else:
        T = carried_rows.task_a  # A_i u = A_i u_above, as two rows within tau
        G = np.vstack([carried_rows.clf_a, -carried_rows.bar_a, T, -T])
        g = G @ u_above
        h = g + hqp.carry_tol * (1.0 + np.abs(g))
    problem = hq._assemble(rows, ~np.isnan(rows.bar_k), objective, box, G, h)
    return problem, solve_with_cvxpy(*problem)


@pytest.mark.parametrize("backend", ["daqp", "clarabel"])
def test_fast_path_matches_cvxpy_on_controller_qps(eelume, backend):
    """Both levels of hierarchical steps: objective within 1e-5 relative, rows within 1e-6."""
    rng = np.random.default_rng(11)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    ctrl = hierarchical_controller(eelume, tasks)
    m = eelume.n_inputs
    for _ in range(5):
        x = safe_random_state(eelume, rng)
        set_random_references(tasks, eelume, x, rng)
        ctrl.reset()
        ctx = ctrl.compute(x).context
        levels = [
            Level(*level_rows(level, ctx), level_task_rows(level, ctx)) for level in ctrl.levels
        ]
        ctrl.reset()  # the objective's rate penalty is anchored at u_prev = 0
        objective = ctrl.objectives([t.io_terms(ctx) for t in ctrl.tasks], ctx)
        shapes = [hq.LevelShape.of(level) for level in levels]
        hqp = HierarchicalQP(m, shapes, ctrl.u_max, ctrl.du_max, backend=backend)
        res = hqp.solve(levels, objective, np.zeros(m))
        assert res.rung == 0, res.message
        rows = [hq._level_rows(level, m, k) for k, level in enumerate(levels)]
        u1 = np.clip(res.levels[0].z[:m], *hqp.box(np.zeros(m)))
        for k, carried, u_above in ((0, None, None), (1, rows[0], u1)):
            problem, ref = oracle_level(rows[k], carried, objective[k], hqp, u_above)
            assert ref.solved, ref.status
            fast = res.levels[k]
            assert abs(fast.objective - ref.objective) <= 1e-5 * (1.0 + abs(ref.objective))
            assert fast.objective == pytest.approx(problem.objective(fast.z), rel=1e-9, abs=1e-9)
            assert problem.scaled_violation(fast.z) <= 1e-6
            assert problem.violation(fast.z) <= 1e-6 * (1.0 + np.abs(problem.b).max())


# ------------------------------------------------------------- bad configurations
def test_obstacle_containing_start_is_rejected(eelume):
    cfg = ScenarioConfig.load(duration=1.0)
    x0 = cfg.initial_vector(eelume)
    ee = eelume.end_effector_pose(x0[: eelume.n_config])[:3, 3]
    tasks = thesis_tasks(eelume, [(ee + 0.05, 0.3)])
    with pytest.raises(ConfigurationError, match="obstacle1"):
        hierarchical_controller(eelume, tasks).check_initial_state(x0)
    bad = ScenarioConfig.load(duration=1.0, obstacles=[{"center": ee.tolist(), "radius": 0.3}])
    with pytest.raises(ConfigurationError, match="obstacle1"):
        run_scenario(bad, "hierarchical", progress=False)


def test_joint_limits_excluding_start_are_rejected():
    model = AIAUV(VehicleParams.eelume(joint_limits=[[0.6, 1.0]] * 8))
    ctrl = hierarchical_controller(model, thesis_tasks(model, [OBSTACLE]))
    x0 = model.initial_state(p=BASE0, theta=THETA0)
    with pytest.raises(ConfigurationError, match="joint1_lower"):
        ctrl.check_initial_state(x0)


def test_wrong_shapes_and_non_finite_inputs(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    ctrl = hierarchical_controller(eelume, tasks)
    with pytest.raises(InputShapeError, match=r"\(3,\)"):
        tasks.ee_position.set_reference(np.zeros(4))
    with pytest.raises(InputShapeError):
        tasks.ee_attitude.set_reference(np.zeros(3))
    with pytest.raises(NonFiniteError):
        tasks.base_position.set_reference([0.0, np.nan, 0.0])
    with pytest.raises(InputShapeError, match="state"):
        ctrl.compute(np.zeros(eelume.n_state - 1))
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    x[-1] = np.inf
    with pytest.raises(NonFiniteError):
        ctrl.compute(x)


def test_a_given_context_is_the_one_compute_would_build(eelume):
    from aiauv_gym.control.context import build_context

    rng = np.random.default_rng(7)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    x = safe_random_state(eelume, rng)
    set_random_references(tasks, eelume, x, rng)
    own, given = hierarchical_controller(eelume, tasks), hierarchical_controller(eelume, tasks)
    ctx = build_context(eelume, x, 0.3)
    for _ in range(3):  # the same steps (the rate anchor moves along)
        a, b = own.compute(x, 0.3), given.compute(x, 0.3, ctx)
        assert np.array_equal(a.u, b.u) and b.context is ctx
    other = x.copy()
    other[0] += 1e-9
    with pytest.raises(ConfigurationError, match="ctx"):
        given.compute(other, 0.3, ctx)
    with pytest.raises(ConfigurationError, match="ctx"):
        given.compute(x, 0.4, ctx)


def test_bad_levels_are_rejected(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    with pytest.raises(ConfigurationError, match="empty"):
        CLFECBFController(eelume, [[tasks.ee_position], []])
    with pytest.raises(ConfigurationError, match="empty|level"):
        CLFECBFController(eelume, [])
    with pytest.raises(ConfigurationError, match="str"):
        CLFECBFController(eelume, [[tasks.ee_position, "base"]])
    with pytest.raises(ConfigurationError, match="at least one equality task"):
        CLFECBFController(eelume, [tasks.barriers])
    with pytest.raises(ConfigurationError, match="unique"):
        CLFECBFController(eelume, [[tasks.ee_position], [tasks.ee_position]])


def test_bad_scenario_configs_are_rejected():
    cfg = ScenarioConfig.load(duration=1.0)
    with pytest.raises(ValueError, match="controller"):
        run_scenario(cfg, "pid", progress=False)
    segments = [dict(s) for s in cfg.segments]
    segments[0]["start"] = 10.0
    with pytest.raises(ConfigurationError, match="begin at 0"):
        ScenarioConfig.load(segments=segments)
    with pytest.raises(ConfigurationError, match="'control_period' must be > 0"):
        ScenarioConfig.load(control_period=0.0)
    with pytest.raises(SystemExit):
        scenario_main(["--controller", "pid"])


# --------------------------------------------------------------- fallback ladder
class ContradictoryBarriers(Barrier):
    """Two violated barriers on joint 1 with opposite Jacobians: no input meets both.

    Rows ``a u >= -J a_0 + k_0 h_0`` and ``-a u >= J a_0 + k_0 h_0`` with
    ``h_0 = 10`` need ``a u >= c + 30`` and ``a u <= c - 30``.
    """

    def __init__(self, name: str = "contradiction"):
        super().__init__([f"{name}_a", f"{name}_b"])

    def output(self, ctx) -> BarrierOutput:
        jac = np.zeros((2, ctx.n_dof))
        jac[0, 6], jac[1, 6] = 1.0, -1.0
        return BarrierOutput(np.full(2, -10.0), np.zeros(2), jac, np.zeros(2))


def test_infeasible_first_level_softens_and_reports(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    levels = [[ContradictoryBarriers(), tasks.ee_position], [tasks.base_position]]
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    step = CLFECBFController(eelume, levels).compute(x)
    assert step.qp.rung == 2 and step.qp.status == hq.STATUS_SOFTENED
    assert np.all(np.isfinite(step.u))
    slack = step.qp.slacks[0]
    assert slack["contradiction_a"] + slack["contradiction_b"] > 1.0  # a real violation
    assert "level 1 failed" in step.qp.message
    with pytest.raises(QPError) as info:
        CLFECBFController(eelume, levels, raise_on_failure=True).compute(x)
    assert info.value.status and info.value.status != "optimal"
    assert info.value.data["level"] == 0


def test_infeasible_second_level_keeps_first_level_input(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    levels = [[*tasks.barriers, tasks.ee_position], [ContradictoryBarriers(), tasks.base_position]]
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    ctrl = CLFECBFController(eelume, levels)
    step = ctrl.compute(x)
    assert step.qp.rung == 1 and step.qp.status == hq.STATUS_DROPPED
    assert step.qp.dropped_levels == (1,)
    lo, hi = ctrl.qp.box(np.zeros(eelume.n_inputs))
    np.testing.assert_allclose(step.u, np.clip(step.qp.levels[0].z[: eelume.n_inputs], lo, hi))
    with pytest.raises(QPError) as info:
        CLFECBFController(eelume, levels, raise_on_failure=True).compute(x)
    assert info.value.data["level"] == 1


def test_n_task_controller_is_one_level(eelume):
    """The N-task controller holds every task and barrier in one QP."""
    tasks = thesis_tasks(eelume, [OBSTACLE])
    ctrl = n_task_controller(eelume, tasks)
    assert ctrl.qp.n_levels == 1 and len(ctrl.levels[0]) == len(tasks.barriers) + 4
    step = ctrl.compute(eelume.initial_state(p=BASE0, theta=THETA0))
    assert step.qp.rung == 0 and set(step.task_errors) == {t.name for t in ctrl.tasks}


# ------------------------------------------------------------ rate-aware rows
def test_rate_aware_rows_hold_at_the_solution(eelume):
    """barrier_rows="rate_aware": the QP's barrier rows are RateAwareECBF's, and hold."""
    from aiauv_gym.control.barriers import RateAwareECBF
    from aiauv_gym.control.context import build_context

    rng = np.random.default_rng(11)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    ctrl = hierarchical_controller(eelume, tasks, barrier_rows="rate_aware", control_period=0.1)
    ra = RateAwareECBF(eelume, 0.1)
    plain = hierarchical_controller(eelume, thesis_tasks(eelume, [OBSTACLE]))
    differs = solved = 0
    for _ in range(8):
        x = safe_random_state(eelume, rng)
        set_random_references(tasks, eelume, x, rng)
        u_prev = rng.uniform(-0.05, 0.05, eelume.n_inputs)  # inside the rate box of 0
        ctrl.u_prev = u_prev.copy()
        step = ctrl.compute(x)
        if step.qp.rung:  # a fallback softened the rows: nothing to check
            continue
        solved += 1
        rows = ra.rows(tasks.barriers, build_context(eelume, x), u_prev)
        for row in rows:  # hard rows: a u >= b at the returned input
            assert row.a @ step.u >= row.b - 1e-6 * max(1.0, abs(row.b)), row.name
        plain.u_prev = u_prev.copy()
        differs += not np.allclose(plain.compute(x).u, step.u)
    assert solved >= 6
    assert differs  # the rows are not the sampled ECBF's


def test_rate_aware_flow_context_follows_the_given_builder(eelume):
    """With a residual force in the step's context, the flow context must carry it too:
    with the same builder the rows do not depend on the finite-difference step eps,
    with the model's plain context they jump by residual / eps."""
    from aiauv_gym.control.barriers import RateAwareECBF
    from aiauv_gym.control.disturbance import disturbed_context

    rng = np.random.default_rng(3)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    x = safe_random_state(eelume, rng)
    u_prev = rng.uniform(-5.0, 5.0, eelume.n_inputs)
    tau = np.r_[20.0, -10.0, 5.0, np.zeros(3 + eelume.n_joints)]

    def builder(xf, tf):
        return disturbed_context(eelume, xf, tf, tau)

    ctx = builder(x, 0.0)
    bounds = {}
    for eps in (1e-3, 1e-4):
        ra = RateAwareECBF(eelume, 0.1, eps=eps)
        bounds[eps, True] = np.array(
            [r.b for r in ra.rows(tasks.barriers, ctx, u_prev, context_fn=builder)]
        )
        bounds[eps, False] = np.array([r.b for r in ra.rows(tasks.barriers, ctx, u_prev)])
    same = np.abs(bounds[1e-3, True] - bounds[1e-4, True])
    jump = np.abs(bounds[1e-3, False] - bounds[1e-4, False])
    assert same.max() < 0.05 * jump.max()


def test_rate_aware_rows_need_a_control_period(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    with pytest.raises(ConfigurationError, match="control_period"):
        hierarchical_controller(eelume, tasks, barrier_rows="rate_aware")
    with pytest.raises(ConfigurationError, match="barrier_rows"):
        hierarchical_controller(eelume, tasks, barrier_rows="sampled")


def test_robust_rows_hold_for_every_acceleration_error_inside_mu(eelume):
    """row_uncertainty=mu: at the QP's input the nominal row holds for the thrusters'
    and torques' effects scaled by any factors in [1 - mu, 1 + mu] and the drift off by
    mu of itself (the four vertex rows), which the nominal rows' solution does not."""
    from aiauv_gym.control.barriers import RateAwareECBF
    from aiauv_gym.control.context import build_context

    mu, p = 0.2, eelume.n_inputs - eelume.n_joints
    rng = np.random.default_rng(12)
    tasks = thesis_tasks(eelume, [OBSTACLE])
    ctrl = hierarchical_controller(
        eelume, tasks, barrier_rows="rate_aware", control_period=0.1, row_uncertainty=mu
    )
    plain = hierarchical_controller(
        eelume, thesis_tasks(eelume, [OBSTACLE]), barrier_rows="rate_aware", control_period=0.1
    )
    assert ctrl.qp.shapes[0].n_soft == 4 * plain.qp.shapes[0].n_soft
    ra = RateAwareECBF(eelume, 0.1)
    solved = nominal_violates = 0
    for _ in range(10):
        x = safe_random_state(eelume, rng)
        set_random_references(tasks, eelume, x, rng)
        u_prev = rng.uniform(-0.05, 0.05, eelume.n_inputs)
        ctrl.u_prev, plain.u_prev = u_prev.copy(), u_prev.copy()
        step, nominal = ctrl.compute(x), plain.compute(x)
        if step.qp.rung or nominal.qp.rung:
            continue
        solved += 1
        ctx = build_context(eelume, x)
        jac = np.vstack([b.output(ctx).jacobian for b in tasks.barriers])
        drift = np.concatenate([b.output(ctx).drift for b in tasks.barriers])
        _, lf2 = ctx.input_output(jac, drift)
        rows = ra.rows(tasks.barriers, ctx, u_prev)
        worst_nominal = np.inf
        for ft in rng.uniform(1 - mu, 1 + mu, 6):
            fq, fd = rng.uniform(1 - mu, 1 + mu), rng.uniform(-mu, mu)
            for i, row in enumerate(rows):
                # the plant's psi - psi_req at the input: f_T a_T u_T + f_q a_q u_q + d'
                def gap(u, row=row, d=fd * lf2[i], ft=ft, fq=fq):
                    return ft * row.a[:p] @ u[:p] + fq * row.a[p:] @ u[p:] - row.b - d

                assert gap(step.u) >= -1e-6 * max(1.0, abs(row.b)), row.name
                worst_nominal = min(worst_nominal, gap(nominal.u))
        nominal_violates += worst_nominal < -1e-6
    assert solved >= 6
    assert nominal_violates  # the nominal rows are not robust


def test_row_uncertainty_needs_the_rate_aware_rows(eelume):
    tasks = thesis_tasks(eelume, [OBSTACLE])
    with pytest.raises(ConfigurationError, match="rate_aware"):
        hierarchical_controller(eelume, tasks, row_uncertainty=0.1)
    with pytest.raises(ConfigurationError, match="row_uncertainty"):
        hierarchical_controller(
            eelume, tasks, barrier_rows="rate_aware", control_period=0.1, row_uncertainty=1.5
        )
