"""Speed and agreement of the QP backends on random QPs of the thesis size.

Run: ``python benchmarks/bench_qp.py [--n 3000] [--seed 0]`` (about a minute).

The single QP is the N-task controller (5.80): 15 inputs, 4 CLF slacks
(19 variables), 4 CLF rows and 18 hard ECBF rows, the box |u| <= 50 N joined
with a rate bound. The two-level hierarchy is (5.81)-(5.82). Problems are feasible
by construction: a point u0 in the box satisfies every barrier row with margin.
All methods are timed side by side in one run on the same problems; the
reference for agreement is cvxpy (Clarabel) rebuilt for every solve. Level 1 of
the hierarchy has a unique optimal value; level 2 depends on the level-1 input,
which is not unique (H = A^T A is singular), and on the carry tolerance, so its
agreement is looser.
"""

from __future__ import annotations

import argparse
import platform
import time

import cvxpy as cp
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, nonnegative_int, positive_int
from aiauv_gym.control.hierarchy import BarrierRow, CLFRow, HierarchicalQP, Level, Objective
from aiauv_gym.control.qp import CvxpyParamQP, DenseQP, QPProblem, solve_with_cvxpy

M, N_CLF, N_BAR, U_MAX, DU_MAX = 15, 4, 18, 50.0, 10.0


def random_rows(
    rng: np.random.Generator,
) -> tuple[list[CLFRow], list[BarrierRow], Objective, np.ndarray]:
    """Random CLF rows, feasible-by-design barrier rows, objective and u_prev."""
    A_mu, b_mu = rng.normal(size=(14, M)), 5.0 * rng.normal(size=14)
    u_prev = rng.uniform(-45.0, 45.0, M)
    lo, hi = np.clip(u_prev - DU_MAX, -U_MAX, U_MAX), np.clip(u_prev + DU_MAX, -U_MAX, U_MAX)
    u0 = rng.uniform(lo, hi)
    clf = [
        CLFRow(3.0 * rng.normal(size=M), 20.0 * rng.normal(), 10.0 ** rng.uniform(0, 3), f"V{i}")
        for i in range(N_CLF)
    ]
    bars = []
    for j in range(N_BAR):
        a = rng.normal(size=M)
        bars.append(BarrierRow(a, float(a @ u0 - rng.uniform(0.0, 3.0)), None, f"h{j}"))
    return clf, bars, Objective.from_virtual_input(A_mu, b_mu), u_prev


def single_qp(clf: list[CLFRow], bars: list[BarrierRow], obj: Objective, u_prev) -> QPProblem:
    """Write the N-task QP (5.80) over z = (u, delta) by hand."""
    n = M + len(clf)
    P = np.zeros((n, n))
    P[:M, :M] = 2.0 * obj.H
    P[M:, M:] = np.diag([2.0 * r.weight for r in clf])
    q = np.r_[obj.c, np.zeros(len(clf))]
    A_clf = np.hstack([np.array([r.a for r in clf]), -np.eye(len(clf))])
    A_bar = np.hstack([-np.array([r.a for r in bars]), np.zeros((len(bars), len(clf)))])
    b = np.r_[[r.b for r in clf], [-r.b for r in bars]]
    lo = np.clip(u_prev - DU_MAX, -U_MAX, U_MAX)
    hi = np.clip(u_prev + DU_MAX, -U_MAX, U_MAX)
    inf = np.full(len(clf), np.inf)
    return QPProblem(P, q, np.vstack([A_clf, A_bar]), b, np.r_[lo, -inf], np.r_[hi, inf])


def cvxpy_hierarchy(levels: list[Level], obj: Objective, u_prev, tol: float = 1e-7) -> list:
    """Independent cvxpy statement of Algorithm 1 ((3.56) then (3.68)); returns u per level."""
    lo = np.clip(u_prev - DU_MAX, -U_MAX, U_MAX)
    hi = np.clip(u_prev + DU_MAX, -U_MAX, U_MAX)
    us, done = [], []
    for level in levels:
        u, d = cp.Variable(M), cp.Variable(len(level.clf_rows))
        cost = cp.quad_form(u, cp.psd_wrap(obj.H)) + obj.c @ u
        cons = [u >= lo, u <= hi]
        for i, r in enumerate(level.clf_rows):
            cons.append(r.a @ u <= r.b + d[i])
            cost += r.weight * cp.square(d[i])
        if level.barrier_rows:
            bar = np.array([r.a for r in level.barrier_rows])
            cons.append(bar @ u >= np.array([r.b for r in level.barrier_rows]))
        if done:  # (3.63)-(3.64): earlier rows frozen at the last solution
            G = np.array([r.a if isinstance(r, CLFRow) else -r.a for r in done])
            g = G @ us[-1]
            cons.append(G @ u <= g + tol * (1 + np.abs(g)))
        cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL")
        us.append(np.clip(u.value, lo, hi))
        done += list(level.clf_rows) + list(level.barrier_rows)
    return us


def level_cost(level: Level, obj: Objective, u: np.ndarray) -> float:
    """Level objective at u with the CLF slacks at their best values for that u."""
    cost = u @ obj.H @ u + obj.c @ u
    return float(cost + sum(r.weight * max(0.0, r.a @ u - r.b) ** 2 for r in level.clf_rows))


def rel_gaps(levels, obj, ours: list, ref: list) -> list[float]:
    """Relative difference of each level's objective, ours against cvxpy's."""
    gaps = []
    for level, u, v in zip(levels, ours, ref, strict=True):
        a, b = level_cost(level, obj, u), level_cost(level, obj, v)
        gaps.append(abs(a - b) / (1 + abs(b)))
    return gaps


def stats(times: list[float]) -> tuple[float, float]:
    """Median and 95th percentile in milliseconds."""
    return float(np.median(times) * 1e3), float(np.percentile(times, 95) * 1e3)


def timed(solve, problems):
    """Solve every problem with ``solve(problem)``; return (results, wall times)."""
    results, times = [], []
    for pr in problems:
        t0 = time.perf_counter()
        results.append(solve(pr))
        times.append(time.perf_counter() - t0)
    return results, times


def bench_single(n: int, rng: np.random.Generator) -> None:
    """Time the four ways of solving the single QP and check agreement."""
    problems = [single_qp(*random_rows(rng)) for _ in range(n)]
    n_var, n_ineq = problems[0].n_var, problems[0].n_ineq
    param, clar, dq = CvxpyParamQP(n_var, n_ineq), DenseQP(n_var, n_ineq, "clarabel"), None
    dq = DenseQP(n_var, n_ineq, "daqp")
    methods = {
        "cvxpy rebuilt every solve": lambda p: solve_with_cvxpy(*p),
        "cvxpy with Parameters": lambda p: param.solve(*p),
        "Clarabel persistent (update)": lambda p: clar.solve(*p),
        "DAQP warm (+Clarabel fallback)": lambda p: dq.solve(*p),
    }
    runs = {name: timed(f, problems) for name, f in methods.items()}
    ref = runs["cvxpy rebuilt every solve"]
    base = np.median(ref[1])
    print(f"\nSingle QP (5.80): {n} problems, {n_var} variables, {n_ineq} rows + box")
    print(
        f"{'method':34s} {'median ms':>10s} {'p95 ms':>8s} {'speed-up':>9s} "
        f"{'max rel obj err':>16s} {'max viol':>9s} {'unsolved':>8s} {'fallbacks':>9s}"
    )
    for name, (res, times) in runs.items():
        med, p95 = stats(times)
        err = max(
            abs(r.objective - q.objective) / (1 + abs(q.objective))
            for r, q in zip(res, ref[0], strict=True)
            if r.solved and q.solved
        )
        viol = max(p.violation(r.z) for p, r in zip(problems, res, strict=True) if r.solved)
        unsolved = sum(not r.solved for r in res)
        falls = sum(r.backend == "daqp->clarabel" for r in res)
        print(
            f"{name:34s} {med:10.3f} {p95:8.3f} {base / np.median(times):8.1f}x "
            f"{err:16.2e} {viol:9.1e} {unsolved:8d} {falls:9d}"
        )


def bench_hierarchy(n: int, rng: np.random.Generator) -> None:
    """Time the two-level hierarchy (5.81)-(5.82) per backend; check against cvxpy."""
    cases = []
    for _ in range(n):
        clf, bars, obj, u_prev = random_rows(rng)
        cases.append(([Level(clf[:2], bars), Level(clf[2:], ())], obj, u_prev))
    shapes = [(2, N_BAR, 0), (2, 0, 0)]
    n_ref = min(n, 300)
    refs = [cvxpy_hierarchy(*case) for case in cases[:n_ref]]
    print(f"\nTwo-level hierarchy (5.81)-(5.82): {n} problems (cvxpy reference on {n_ref})")
    print(
        f"{'backend':10s} {'median ms':>10s} {'p95 ms':>8s} {'speed-up':>9s} {'rung>0':>7s} "
        f"{'fallbacks':>9s} {'max rel obj err L1':>19s} {'L2':>9s}"
    )
    base = None
    for backend in ("cvxpy rebuilt", "clarabel", "daqp"):
        if backend == "cvxpy rebuilt":
            _, times = timed(lambda c: cvxpy_hierarchy(*c), cases[:n_ref])
            base = float(np.median(times))
            med, p95 = stats(times)
            print(f"{backend:14s} {med:6.3f} {p95:8.3f} {1.0:8.1f}x")
            continue
        hqp = HierarchicalQP(M, shapes, U_MAX, DU_MAX, backend=backend)
        res, times = timed(lambda c, h=hqp: h.solve(*c), cases)
        med, p95 = stats(times)
        rungs = sum(r.rung > 0 for r in res)
        falls = sum(
            lv is not None and lv.backend == "daqp->clarabel" for r in res for lv in r.levels
        )
        err = np.max(
            [
                rel_gaps(c[0], c[1], [lv.z[:M] for lv in r.levels], ref)
                for r, c, ref in zip(res, cases, refs, strict=False)
                if r.rung == 0
            ],
            axis=0,
        )
        print(
            f"{backend:14s} {med:6.3f} {p95:8.3f} {base / np.median(times):8.1f}x {rungs:7d} "
            f"{falls:9d} {err[0]:19.2e} {err[1]:9.2e}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--n", type=positive_int, default=3000, help="number of random problems")
    parser.add_argument("--seed", type=nonnegative_int, default=0, help="seed of the problems")
    args = parser.parse_args()
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, cvxpy {cp.__version__}, "
        f"{platform.processor() or platform.machine()}"
    )
    rng = np.random.default_rng(args.seed)
    bench_single(args.n, rng)
    bench_hierarchy(args.n, rng)


if __name__ == "__main__":
    main()
