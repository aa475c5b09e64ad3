"""Speed of the CLF-ECBF controllers: one control step, its QPs three ways, scaling, scenario.

Run: ``python benchmarks/bench_controller.py [--steps 300]`` (about 1-2 minutes).

1. A closed-loop rollout of the hierarchical controller on the default vehicle
   (the thesis scenario's first ``--steps`` control steps) records states, inputs
   and references.
2. On those states, side by side: one hierarchical step ``ctrl.compute(x)`` (context,
   task terms, barriers with the actuation-index Hessian, both QPs) and one N-task
   step; then the same QPs (rows taken from the hierarchical step) solved three ways:
   the controller's fast path (:class:`HierarchicalQP`, DAQP with Clarabel fallback),
   cvxpy rebuilt every step from the rows (naive: new Variables and Problem, CLARABEL)
   and cvxpy with Parameters (:class:`CvxpyParamQP`, one persistent problem per level).
   For the hierarchy every way solves level 1, then level 2 with the carried rows.
3. The time split of a hierarchical step.
4. How the step grows with ``VehicleParams.chain(n)``, n = 4, 8, 16 joints (without the
   actuation-index barrier: a chain's sigma_b = det(B B^T) can be 0).
5. The full 400-s scenario per controller (``run_scenario``, no progress bar).

Times are medians (and p95) of single calls timed with ``time.perf_counter``.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable
from functools import partial

import cvxpy as cp
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.control import hierarchy as hq
from aiauv_gym.control.barriers import ActuationIndexBarrier, Barrier
from aiauv_gym.control.context import build_context
from aiauv_gym.control.controller import hierarchical_controller, thesis_tasks
from aiauv_gym.control.hierarchy import Level
from aiauv_gym.control.qp import CvxpyParamQP
from aiauv_gym.control.reference import PoseReference
from aiauv_gym.control.tasks import EqualityTask
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model.rotations import rot_to_quat
from aiauv_gym.scenario import ScenarioConfig, compute_metrics, run_scenario
from aiauv_gym.scenario.config import active_setpoint
from aiauv_gym.scenario.runner import make_controller

TARGET_STEP_MS, TARGET_SPEEDUP, TARGET_SCENARIO_S = 1.0, 20.0, 10.0
CHAIN_JOINTS = (4, 8, 16)


def stats(samples_s: list[float]) -> tuple[float, float]:
    """Median and p95 [ms]."""
    a = 1e3 * np.asarray(samples_s)
    return float(np.median(a)), float(np.percentile(a, 95))


def timed(fn: Callable[[], object]) -> tuple[float, object]:
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def set_references(ctrl, ref_row: tuple) -> None:
    pos, att = ref_row
    ctrl.task("ee_position").set_reference(*pos)
    ctrl.task("ee_attitude").set_reference(*att)


def rollout(cfg: ScenarioConfig, model: AIAUV, steps: int) -> list[tuple]:
    """(x, u_prev, references) along the hierarchical closed loop of the scenario."""
    ctrl = make_controller("hierarchical", model, cfg)
    x = cfg.initial_vector(model)
    ctrl.task("base_position").set_reference(cfg.base_target(model))
    setpoints = cfg.setpoints(model)
    pose0 = model.end_effector_pose(x[: model.n_config])
    ref = PoseReference(cfg.reference["damping"], cfg.reference["natural_frequency"])
    tgt = ref.reset(pose0[:3, 3], rot_to_quat(pose0[:3, :3]))
    out = []
    for k in range(steps):
        sp = setpoints[active_setpoint(setpoints, k * cfg.control_period)]
        refs = (
            (tgt.position, tgt.velocity, tgt.acceleration),
            (tgt.quaternion, tgt.angular_velocity, tgt.angular_acceleration),
        )
        set_references(ctrl, refs)
        out.append((x, ctrl.u_prev.copy(), refs))
        u = ctrl.compute(x, k * cfg.control_period).u
        x = model.step(x, u, cfg.control_period)
        tgt = ref.step(sp.position, sp.quaternion, cfg.control_period)
    return out


# ------------------------------------------------------------------ cvxpy ways
def naive_level(level: Level, obj, lo, hi, carried: tuple | None) -> np.ndarray:
    """Build one level's QP from its rows with fresh cvxpy objects and solve it."""
    m = lo.size
    u = cp.Variable(m)
    clf, bars = level.clf_rows, level.barrier_rows
    d = cp.Variable(len(clf))
    cost = cp.quad_form(u, cp.psd_wrap(obj.H)) + obj.c @ u
    cost += cp.sum(cp.multiply(np.array([r.weight for r in clf]), cp.square(d)))
    cons = [u >= lo, u <= hi, np.array([r.a for r in clf]) @ u <= np.array([r.b for r in clf]) + d]
    if bars:
        cons.append(np.array([r.a for r in bars]) @ u >= np.array([r.b for r in bars]))
    if carried is not None:
        cons.append(carried[0] @ u <= carried[1])
    cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL")
    return np.clip(u.value, lo, hi)


def naive_hierarchy(levels: list[Level], objs: list, lo, hi, tol: float) -> np.ndarray:
    """Level 1, then level 2 with the carried rows, each rebuilt in cvxpy."""
    u1 = naive_level(levels[0], objs[0], lo, hi, None)
    return naive_level(levels[1], objs[1], lo, hi, carried_rows(levels[0], u1, tol))


def carried_rows(level: Level, u_above: np.ndarray, tol: float) -> tuple:
    """(G, h) of the carried rows (3.63)-(3.64) of ``level`` at its solution, plus
    ``|T u - T u*| <= tol`` for its task output rows T when the level has them."""
    T = np.zeros((0, u_above.size)) if level.task_rows is None else level.task_rows
    G = np.vstack([[r.a for r in level.clf_rows], [-r.a for r in level.barrier_rows], T, -T])
    g = G @ u_above
    return G, g + tol * (1.0 + np.abs(g))


def problems(hqp, levels, objs, u_prev, first_u):
    """The QPProblems of both levels as the hierarchy assembles them (one objective each)."""
    m = hqp.m
    lo, hi = hqp.box(u_prev)
    box = hq._Box(lo, hi, -hqp.u_max, hqp.u_max)
    rows = [hq._level_rows(lv, m, k) for k, lv in enumerate(levels)]
    out, G, h = [], np.zeros((0, m)), np.zeros(0)
    for k, r in enumerate(rows):
        soft = ~np.isnan(r.bar_k)
        out.append(hq._assemble(r, soft, objs[k], box, G, h))
        if k == 0 and first_u is not None:
            G = np.vstack([r.clf_a, -r.bar_a, r.task_a, -r.task_a])
            g = G @ first_u
            h = g + hqp.carry_tol * (1.0 + np.abs(g))
    return out


def param_hierarchy(solvers, hqp, levels, objs, u_prev) -> np.ndarray:
    """Level 1 then level 2 through persistent Parameter-based cvxpy problems."""
    m = hqp.m
    lo, hi = hqp.box(u_prev)
    pr1 = problems(hqp, levels[:1], objs, u_prev, None)[0]
    u1 = np.clip(solvers[0].solve(*pr1).z[:m], lo, hi)
    pr2 = problems(hqp, levels, objs, u_prev, u1)[1]
    return np.clip(solvers[1].solve(*pr2).z[:m], lo, hi)


# ------------------------------------------------------------------- sections
def step_times(ctrl, data) -> list[float]:
    out = []
    for x, u_prev, refs in data:
        set_references(ctrl, refs)
        ctrl.u_prev = u_prev.copy()
        out.append(timed(lambda x=x: ctrl.compute(x))[0])
    return out


def qp_ways(hier, data) -> dict[str, list[float]]:
    """Fast path, naive cvxpy and cvxpy Parameters on the hierarchical step's QPs."""
    times = {"fast": [], "naive": [], "param": [], "ntask_naive": []}
    m, hqp = hier.model.n_inputs, hier.qp
    solvers = None
    worst = 0.0
    for x, u_prev, refs in data:
        set_references(hier, refs)
        hier.u_prev = u_prev.copy()
        ctx = hier.compute(x).context
        levels = [Level(*rows_of(level, ctx, hier.preserve)) for level in hier.levels]
        hier.u_prev = u_prev.copy()
        obj = hier.objectives([t.io_terms(ctx) for t in hier.tasks], ctx)  # one per level
        lo, hi = hqp.box(u_prev)
        t, res = timed(partial(hqp.solve, levels, obj, u_prev))
        times["fast"].append(t)
        t, _ = timed(partial(naive_hierarchy, levels, obj, lo, hi, hqp.carry_tol))
        times["naive"].append(t)
        if solvers is None:
            prs = problems(hqp, levels, obj, u_prev, np.zeros(m))
            solvers = [CvxpyParamQP(p.n_var, p.n_ineq) for p in prs]
            param_hierarchy(solvers, hqp, levels, obj, u_prev)  # build (not timed)
        t, _ = timed(partial(param_hierarchy, solvers, hqp, levels, obj, u_prev))
        times["param"].append(t)
        merged = hq.merge_levels(levels)
        t, _ = timed(partial(naive_level, merged, obj[-1], lo, hi, None))
        times["ntask_naive"].append(t)
        pr1 = problems(hqp, levels[:1], obj, u_prev, None)[0]
        z1 = res.levels[0].z
        u1n = naive_level(levels[0], obj[0], lo, hi, None)
        f_naive = pr1.objective(
            np.r_[u1n, np.maximum(0, [r.a @ u1n - r.b for r in levels[0].clf_rows])]
        )
        worst = max(worst, abs(pr1.objective(z1) - f_naive) / (1 + abs(f_naive)))
    times["agreement"] = worst
    return times


def rows_of(level: list, ctx, preserve: str) -> tuple[list, list, np.ndarray | None]:
    """A level's CLF rows, barrier rows and (``preserve="outputs"``) task output rows."""
    tasks = [i for i in level if isinstance(i, EqualityTask)]
    bars = [r for i in level if isinstance(i, Barrier) for r in i.rows(ctx)]
    task_rows = np.vstack([t.io_terms(ctx).A for t in tasks]) if preserve == "outputs" else None
    return [t.clf_row(ctx) for t in tasks], bars, task_rows


def split(ctrl, data) -> dict[str, list[float]]:
    """Time split of ``ctrl.compute``: context, tasks, barriers (actuation apart), QP."""
    parts = {k: [] for k in ("context", "tasks", "barriers", "actuation", "qp")}
    for x, u_prev, refs in data:
        set_references(ctrl, refs)
        t0 = time.perf_counter()
        ctx = build_context(ctrl.model, x)
        t1 = time.perf_counter()
        ios, levels, t_task, t_bar, t_act = [], [], 0.0, 0.0, 0.0
        for level in ctrl.levels:
            clf, bars, task_rows = [], [], []
            for item in level:
                s = time.perf_counter()
                if isinstance(item, EqualityTask):
                    io = item.io_terms(ctx)
                    ios.append(io)
                    clf.append(item.clf_row(ctx, io))
                    task_rows.append(io.A)
                    t_task += time.perf_counter() - s
                else:
                    bars.extend(item.rows(ctx))
                    dt = time.perf_counter() - s
                    t_bar += dt
                    t_act += dt if isinstance(item, ActuationIndexBarrier) else 0.0
            outputs = np.vstack(task_rows) if ctrl.preserve == "outputs" else None
            levels.append(Level(clf, bars, outputs))
        ctrl.u_prev = u_prev.copy()
        s = time.perf_counter()
        ctrl.qp.solve(levels, ctrl.objectives(ios, ctx), u_prev)
        parts["qp"].append(time.perf_counter() - s)
        parts["context"].append(t1 - t0)
        parts["tasks"].append(t_task)
        parts["barriers"].append(t_bar)
        parts["actuation"].append(t_act)
    return parts


def chain_steps(n: int, states: int, rng: np.random.Generator) -> list[float]:
    model = AIAUV(VehicleParams.chain(n))
    far = ([50.0, 50.0, 50.0], 0.3)
    tasks = thesis_tasks(model, [far], actuation_barrier=False)
    ctrl = hierarchical_controller(model, tasks, du_max=1.0)
    out = []
    for _ in range(states):
        theta = 0.3 * rng.uniform(-1, 1, n)
        zeta = 0.05 * rng.normal(size=model.n_dof)
        x = model.initial_state(theta=theta, zeta=zeta)
        pose = model.end_effector_pose(x[: model.n_config])
        tasks.ee_position.set_reference(pose[:3, 3] + 0.05 * rng.normal(size=3))
        tasks.ee_attitude.set_reference(rot_to_quat(pose[:3, :3]))
        ctrl.reset()
        ctrl.compute(x)  # warm the persistent solvers on this state
        ctrl.reset()
        out.append(timed(lambda x=x: ctrl.compute(x))[0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--steps", type=positive_int, default=300, help="rollout states")
    parser.add_argument("--no-scenario", action="store_true", help="skip the 400-s runs")
    args = parser.parse_args()
    cfg = ScenarioConfig.load()
    model = AIAUV(integrator=cfg.integrator, max_substep=cfg.max_substep)
    print(
        f"# bench_controller ({platform.machine()}, {platform.python_version()}, "
        f"{args.steps} states of the scenario's closed loop)"
    )
    data = rollout(cfg, model, args.steps)
    hier = make_controller("hierarchical", model, cfg)
    ntask = make_controller("n_task", model, cfg)
    for c in (hier, ntask):
        c.task("base_position").set_reference(cfg.base_target(model))
        step_times(c, data[:20])  # warm-up (numba caches, solver set-up)
    h_step, n_step = stats(step_times(hier, data)), stats(step_times(ntask, data))
    ways = qp_ways(hier, data)
    fast, naive, param = stats(ways["fast"]), stats(ways["naive"]), stats(ways["param"])
    nt_naive = stats(ways["ntask_naive"])
    parts = {k: stats(v) for k, v in split(hier, data).items()}

    print("\n## One control step, default vehicle (8 joints, 15 inputs)\n")
    print("| what | median [ms] | p95 [ms] | vs naive cvxpy (median) | target |")
    print("|---|---:|---:|---:|---|")
    rows = [
        (
            "hierarchical step `ctrl.compute(x)` (all terms + 2 QPs)",
            h_step,
            naive,
            f"<= {TARGET_STEP_MS} ms, >= {TARGET_SPEEDUP:.0f}x",
        ),
        ("N-task step `ctrl.compute(x)` (all terms + 1 QP)", n_step, nt_naive, ""),
        ("hierarchy QPs only, fast path (DAQP, Clarabel fallback)", fast, naive, ""),
        ("hierarchy QPs, cvxpy with Parameters (CvxpyParamQP)", param, naive, ""),
        ("hierarchy QPs, cvxpy rebuilt every step (naive, CLARABEL)", naive, naive, ""),
        ("N-task QP, cvxpy rebuilt every step (naive, CLARABEL)", nt_naive, nt_naive, ""),
    ]
    for name, (med, p95), ref, target in rows:
        print(f"| {name} | {med:.3f} | {p95:.3f} | {ref[0] / med:.1f}x | {target} |")
    ok_step = h_step[0] <= TARGET_STEP_MS
    ok_speed = naive[0] / h_step[0] >= TARGET_SPEEDUP
    print(
        f"\nhierarchical step: {h_step[0]:.3f} ms median "
        f"({'meets' if ok_step else 'MISSES'} <= {TARGET_STEP_MS} ms); "
        f"{naive[0] / h_step[0]:.0f}x faster than the naive cvxpy QPs alone "
        f"({'meets' if ok_speed else 'MISSES'} >= {TARGET_SPEEDUP:.0f}x). "
        f"Level-1 objective, fast vs naive: max rel. difference {ways['agreement']:.1e}."
    )

    print("\n## Time split of a hierarchical step\n")
    print("| part | median [ms] | p95 [ms] |")
    print("|---|---:|---:|")
    labels = {
        "context": "context (model terms, EE kinematics)",
        "tasks": "4 equality tasks (A, b, CLF rows)",
        "barriers": "barriers (all rows)",
        "actuation": "  of which actuation index (gradient, Hessian along the joint rates)",
        "qp": "QPs (assembly + 2 solves)",
    }
    for k, label in labels.items():
        print(f"| {label} | {parts[k][0]:.3f} | {parts[k][1]:.3f} |")

    print(
        "\n## Scaling with the number of joints (VehicleParams.chain(n), "
        "actuation-index barrier off)\n"
    )
    print("| joints | inputs | median [ms] | p95 [ms] |")
    print("|---:|---:|---:|---:|")
    rng = np.random.default_rng(0)
    for n in CHAIN_JOINTS:
        med, p95 = stats(chain_steps(n, 100, rng))
        inputs = AIAUV(VehicleParams.chain(n)).n_inputs
        print(f"| {n} | {inputs} | {med:.3f} | {p95:.3f} |")

    if args.no_scenario:
        return
    print("\n## Full 400-s scenario (run_scenario, progress=False)\n")
    print(
        "| controller | wall [s] | realtime factor | QP median / p95 [ms] | "
        "warm-up step (compile or cache load) [s] | target |"
    )
    print("|---|---:|---:|---:|---:|---|")
    for name in ("hierarchical", "n_task"):
        log = run_scenario(cfg, name, progress=False)
        met = compute_metrics(log, cfg)
        st = met["solve_time_ms"]
        verdict = "meets" if log.wall_time_s <= TARGET_SCENARIO_S else "MISSES"
        print(
            f"| {name} | {log.wall_time_s:.1f} | {met['realtime_factor']:.0f}x | "
            f"{st['median']:.2f} / {st['p95']:.2f} | {met['compile_time_s']:.1f} | "
            f"<= {TARGET_SCENARIO_S:.0f} s ({verdict}) |"
        )


if __name__ == "__main__":
    main()
