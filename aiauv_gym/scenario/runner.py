"""Run the thesis scenario with one controller and log everything plots and metrics need."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from aiauv_gym.control.controller import (
    CLFECBFController,
    hierarchical_controller,
    n_task_controller,
    thesis_tasks,
)
from aiauv_gym.control.decoupled import (
    DecoupledController,
    DecoupledResult,
    decoupled_controller,
)
from aiauv_gym.control.reference import PoseReference
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.rotations import quat_conjugate, quat_multiply, rot_to_quat
from aiauv_gym.scenario.config import ScenarioConfig, active_setpoint

#: The thesis's two unified controllers (``--controller both``).
CONTROLLERS = ("hierarchical", "n_task")
#: Every controller the scenario runs (``--controller all``): the thesis's two and the
#: decoupled baseline of :mod:`aiauv_gym.control.decoupled`.
ALL_CONTROLLERS = (*CONTROLLERS, "decoupled")


@dataclass
class ScenarioLog:
    """Time series of one run (N control steps; arrays have N rows).

    Attributes:
        controller: One of :data:`ALL_CONTROLLERS`.
        t: Time [s]. Shape (N,).
        x: State at each step. Shape (N, 13+2n).
        u: Applied input. Shape (N, m).
        ee_position: End-effector position [m]. Shape (N, 3).
        ee_quaternion: End-effector attitude (sign aligned with the set-point). Shape (N, 4).
        ref_position: Filtered (reference-model) position p_d(t) [m]. Shape (N, 3).
        ref_quaternion: Filtered attitude q_d(t) (sign aligned with the set-point).
            Shape (N, 4).
        setpoint_position: Raw set-point position [m]. Shape (N, 3).
        setpoint_quaternion: Raw set-point attitude. Shape (N, 4).
        segment: Index of the active set-point. Shape (N,).
        barrier_names: Names of the barrier columns.
        barriers: Barrier values h. Shape (N, K).
        task_names: Names of the task-error columns.
        task_errors: ||y|| per task. Shape (N, T).
        solve_time_s: QP time per control step, all levels [s]. Shape (N,).
        rung: Fallback rung per step. Shape (N,).
        base_target: Base set-point [m]. Shape (3,).
        joint_limits: Joint limits [rad]. Shape (n, 2).
        internal_force: Size of the input's component in the null space of the
            actuator matrix B(theta), ``||N^T u||`` [N, N m]. Shape (N,).
        wall_time_s: Wall time of the control loop [s], the warm-up step excluded.
        compile_time_s: Wall time of the set-up before the loop, a thrown-away warm-up
            step (one controller and one model step) included: on a fresh checkout
            it compiles the numba kernels, afterwards it loads them from the cache [s].
        allocation_error: Decoupled controller only (else empty): ``||B u - tau_cmd||``
            of its allocation step [N, N m]. Shape (N,).
        allocation_saturated: Decoupled controller only (else empty): whether a bound
            of the allocation's input/rate box was active. Shape (N,).
    """

    controller: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    ee_position: np.ndarray
    ee_quaternion: np.ndarray
    ref_position: np.ndarray
    ref_quaternion: np.ndarray
    setpoint_position: np.ndarray
    setpoint_quaternion: np.ndarray
    segment: np.ndarray
    barrier_names: list[str]
    barriers: np.ndarray
    task_names: list[str]
    task_errors: np.ndarray
    solve_time_s: np.ndarray
    rung: np.ndarray
    base_target: np.ndarray
    joint_limits: np.ndarray
    internal_force: np.ndarray
    wall_time_s: float
    compile_time_s: float = 0.0
    allocation_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    allocation_saturated: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def save(self, path: str) -> None:
        """Write the log as a compressed ``.npz``."""
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in self.__dict__.items()})


def make_controller(
    name: str, model: AIAUV, cfg: ScenarioConfig
) -> CLFECBFController | DecoupledController:
    """The named controller with the scenario's tasks, gains and bounds."""
    tasks = thesis_tasks(model, cfg.obstacle_list, cfg.gains)
    if name == "decoupled":
        return decoupled_controller(
            model,
            tasks,
            u_max=cfg.u_max,
            du_max=cfg.du_max,
            control_period=cfg.control_period,
            **(cfg.decoupled or {}),
        )
    common = {
        "u_max": cfg.u_max,
        "du_max": cfg.du_max,
        "rate_penalty": cfg.rate_penalty,
        "conditioning": cfg.conditioning,
        "conditioning_kappa": cfg.conditioning_kappa,
        "condition_levels": cfg.condition_levels,
    }
    if name == "hierarchical":
        return hierarchical_controller(
            model,
            tasks,
            preserve=cfg.preserve,
            output_tol=cfg.output_tol,
            carry_barriers=cfg.carry_barriers,
            **common,
        )
    if name == "n_task":
        return n_task_controller(model, tasks, **common)
    raise ConfigurationError(f"controller must be one of {ALL_CONTROLLERS}, got {name!r}")


def _aligned(q: np.ndarray, like: np.ndarray) -> np.ndarray:
    return q if q @ like >= 0 else -q


def internal_force(B: np.ndarray, u: np.ndarray) -> float:
    """``||u - B^+ B u||``: the size of u's component in the null space of B [N, N m].

    Input that moves nothing: thrusts and joint torques that cancel out. B has full
    row rank wherever the actuation-index barrier holds; elsewhere a least-squares
    solve is used.
    """
    bbt = B @ B.T
    try:
        w = np.linalg.solve(bbt, B @ u)
    except np.linalg.LinAlgError:
        w = np.linalg.lstsq(bbt, B @ u, rcond=None)[0]
    return float(np.linalg.norm(u - B.T @ w))


def _warm_up(
    ctrl: CLFECBFController | DecoupledController, model: AIAUV, x: np.ndarray, dt: float
) -> None:
    """One controller and one model step, thrown away (compiles or loads the kernels)."""
    step = ctrl.compute(x, 0.0)
    model.step(x, step.u, dt)
    internal_force(step.context.terms.B, step.u)
    ctrl.reset()


def run_scenario(cfg: ScenarioConfig, controller: str, progress: bool = True) -> ScenarioLog:
    """Simulate the scenario in closed loop.

    Raises:
        ConfigurationError: If the initial state violates a barrier (checked before
            the run starts).
    """
    setup_start = time.perf_counter()
    model = AIAUV(integrator=cfg.integrator, max_substep=cfg.max_substep)
    ctrl = make_controller(controller, model, cfg)
    x = cfg.initial_vector(model)
    ctrl.check_initial_state(x)
    setpoints = cfg.setpoints(model)
    ctrl.task("base_position").set_reference(cfg.base_target(model))
    if any(t.name == "joint_posture" for t in ctrl.tasks):  # prefer the start's posture
        ctrl.task("joint_posture").set_reference(x[7 : model.n_config])
    pose0 = model.end_effector_pose(x[: model.n_config])
    ref = PoseReference(cfg.reference["damping"], cfg.reference["natural_frequency"])
    target = ref.reset(pose0[:3, 3], rot_to_quat(pose0[:3, :3]))
    n, dt = cfg.n_steps, cfg.control_period
    rows: dict[str, list] = {
        k: [] for k in ("x", "u", "pe", "qe", "pr", "qr", "sp", "sq", "seg", "h", "e", "ts", "rung")
    }
    rows["null"], rows["alloc"], rows["sat"] = [], [], []
    _set_targets(ctrl, target)
    _warm_up(ctrl, model, x, dt)
    start = time.perf_counter()
    compile_time = start - setup_start
    for k in tqdm(
        range(n), desc=f"{controller:>12}", disable=not progress, unit="step", mininterval=0.5
    ):
        t = k * dt
        seg = active_setpoint(setpoints, t)
        sp = setpoints[seg]
        _set_targets(ctrl, target)
        step = ctrl.compute(x, t)
        ctx = step.context
        rows["x"].append(x)
        rows["u"].append(step.u)
        rows["pe"].append(ctx.ee_position)
        rows["qe"].append(_aligned(rot_to_quat(ctx.ee_rotation), sp.quaternion))
        rows["pr"].append(target.position)
        rows["qr"].append(_aligned(target.quaternion, sp.quaternion))
        rows["null"].append(internal_force(ctx.terms.B, step.u))
        rows["sp"].append(sp.position)
        rows["sq"].append(sp.quaternion)
        rows["seg"].append(seg)
        rows["h"].append(list(step.barrier_values.values()))
        rows["e"].append(list(step.task_errors.values()))
        rows["ts"].append(step.qp.solve_time_s)
        rows["rung"].append(step.qp.rung)
        if isinstance(step.qp, DecoupledResult):
            rows["alloc"].append(step.qp.allocation_error)
            rows["sat"].append(step.qp.saturated)
        x = model.step(x, step.u, dt)
        target = ref.step(sp.position, sp.quaternion, dt)
    wall = time.perf_counter() - start
    return ScenarioLog(
        controller=controller,
        t=np.arange(n) * dt,
        x=np.array(rows["x"]),
        u=np.array(rows["u"]),
        ee_position=np.array(rows["pe"]),
        ee_quaternion=np.array(rows["qe"]),
        ref_position=np.array(rows["pr"]),
        ref_quaternion=np.array(rows["qr"]),
        setpoint_position=np.array(rows["sp"]),
        setpoint_quaternion=np.array(rows["sq"]),
        segment=np.array(rows["seg"]),
        barrier_names=list(step.barrier_values),
        barriers=np.array(rows["h"]),
        task_names=list(step.task_errors),
        task_errors=np.array(rows["e"]),
        solve_time_s=np.array(rows["ts"]),
        rung=np.array(rows["rung"]),
        base_target=cfg.base_target(model),
        joint_limits=np.asarray(model.params.joint_limits),
        internal_force=np.array(rows["null"]),
        wall_time_s=wall,
        compile_time_s=compile_time,
        allocation_error=np.array(rows["alloc"], dtype=float),
        allocation_saturated=np.array(rows["sat"], dtype=bool),
    )


def _set_targets(ctrl: CLFECBFController | DecoupledController, target) -> None:
    """Hand the reference model's pose and its derivatives to the end-effector tasks."""
    ctrl.task("ee_position").set_reference(target.position, target.velocity, target.acceleration)
    ctrl.task("ee_attitude").set_reference(
        target.quaternion, target.angular_velocity, target.angular_acceleration
    )


def attitude_error(q_setpoint: np.ndarray, q_ee: np.ndarray) -> np.ndarray:
    """||vector part of q_d (x) q_e*|| row by row (dimensionless). Shapes (N, 4) -> (N,)."""
    out = np.empty(len(q_ee))
    for i, (qd, qe) in enumerate(zip(q_setpoint, q_ee, strict=True)):
        out[i] = np.linalg.norm(quat_multiply(qd, quat_conjugate(qe))[1:])
    return out
