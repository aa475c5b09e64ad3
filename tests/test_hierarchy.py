"""Tests of aiauv_gym.control.hierarchy: Algorithm 1, strict priority and the fallback ladder."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from aiauv_gym.control import hierarchy as hq
from aiauv_gym.control.hierarchy import (
    BOX_MARGIN,
    BarrierRow,
    CLFRow,
    HardBarrierLevel,
    HierarchicalQP,
    Level,
    LevelShape,
    Objective,
    SingleLevelQP,
    merge_levels,
)
from aiauv_gym.control.qp import BACKENDS, QPResult
from aiauv_gym.errors import (
    ConfigurationError,
    InputShapeError,
    NonFiniteError,
    ParameterError,
    QPError,
)

M, U_MAX, DU_MAX = 15, 50.0, 10.0


def clf_rows(rng, count, prefix):
    return [
        CLFRow(
            3.0 * rng.normal(size=M), 20.0 * rng.normal(), 10.0 ** rng.uniform(0, 3), f"{prefix}{i}"
        )
        for i in range(count)
    ]


def random_case(rng, n_levels=2, n_soft=0):
    """Thesis-sized levels: level 1 = 2 CLFs + 18 hard ECBFs, lower levels 1-2 CLFs (+ soft)."""
    u_prev = rng.uniform(-45, 45, M)
    lo, hi = np.clip(u_prev - DU_MAX, -U_MAX, U_MAX), np.clip(u_prev + DU_MAX, -U_MAX, U_MAX)
    u0 = rng.uniform(lo, hi)
    bars = []
    for j in range(18):
        a = rng.normal(size=M)
        bars.append(BarrierRow(a, float(a @ u0 - rng.uniform(0, 3)), None, f"h{j}"))
    levels = [Level(clf_rows(rng, 2, "V"), bars)]
    for k in range(1, n_levels):
        soft = [
            BarrierRow(rng.normal(size=M), 30.0 * rng.normal(), 100.0, f"s{k}_{j}")
            for j in range(n_soft)
        ]
        levels.append(Level(clf_rows(rng, 2 if k == 1 else 1, f"W{k}_"), soft))
    obj = Objective.from_virtual_input(rng.normal(size=(14, M)), 5.0 * rng.normal(size=14))
    return levels, obj, u_prev


def level_cost(level, obj, u):
    """Level objective at u with its slacks at their optimal values for that u."""
    cost = u @ obj.H @ u + obj.c @ u
    cost += sum(r.weight * max(0.0, r.a @ u - r.b) ** 2 for r in level.clf_rows)
    cost += sum(
        r.slack_weight * max(0.0, r.b - r.a @ u) ** 2 for r in level.barrier_rows if r.slack_weight
    )
    return cost


def cvxpy_level(level, obj, lo, hi, carried, u_last, carried_outputs=None):
    """Independent cvxpy statement of (3.56) (no carried rows) or (3.68); returns u.

    ``carried_outputs``: task input matrices T kept as T u = T u_last (within the
    hierarchy's tolerance), the ``preserve="outputs"`` mode.
    """
    u = cp.Variable(M)
    d, s = cp.Variable(len(level.clf_rows)), cp.Variable(len(level.barrier_rows))
    cost = cp.quad_form(u, cp.psd_wrap(obj.H)) + obj.c @ u
    cons = [u >= lo, u <= hi]
    for i, r in enumerate(level.clf_rows):
        cons.append(r.a @ u <= r.b + d[i])
        cost += r.weight * cp.square(d[i])
    for j, r in enumerate(level.barrier_rows):
        if r.slack_weight is None:
            cons.append(r.a @ u >= r.b)
        else:
            cons.append(r.a @ u >= r.b - s[j])
            cost += r.slack_weight * cp.square(s[j])
    for r in carried:
        g = float(r.a @ u_last)
        tol = 1e-7 * (1 + abs(g))
        cons.append(r.a @ u <= g + tol if isinstance(r, CLFRow) else r.a @ u >= g - tol)
    if carried_outputs is not None:
        g = carried_outputs @ u_last
        cons.append(cp.abs(carried_outputs @ u - g) <= 1e-7 * (1 + np.abs(g)))
    cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL")
    return u.value


def shapes_of(levels):
    return [LevelShape.of(level) for level in levels]


@pytest.mark.parametrize("backend", BACKENDS)
def test_single_level_matches_cvxpy(backend):
    rng = np.random.default_rng(10)
    levels, obj, u_prev = random_case(rng)
    qp = SingleLevelQP(M, LevelShape.of(merge_levels(levels)), U_MAX, DU_MAX, backend=backend)
    for _ in range(15):
        levels, obj, u_prev = random_case(rng)
        res = qp.solve(levels, obj, u_prev)
        merged = merge_levels(levels)
        lo, hi = qp.box(u_prev)
        u_ref = cvxpy_level(merged, obj, lo, hi, [], None)
        ours, ref = level_cost(merged, obj, res.u), level_cost(merged, obj, u_ref)
        assert res.rung == 0 and res.status == "solved"
        assert abs(ours - ref) <= 1e-5 * (1 + abs(ref))
        assert set(res.slacks[0]) == {"V0", "V1", "W1_0", "W1_1"}


@pytest.mark.parametrize("backend", BACKENDS)
def test_second_level_matches_cvxpy_statement_of_3_68(backend):
    rng = np.random.default_rng(11)
    levels, _, _ = random_case(rng, n_soft=3)
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX, backend=backend)
    for _ in range(15):
        levels, obj, u_prev = random_case(rng, n_soft=3)
        res = hqp.solve(levels, obj, u_prev)
        assert res.rung == 0, res.message
        lo, hi = hqp.box(u_prev)
        u1 = np.clip(res.levels[0].z[:M], lo, hi)
        carried = list(levels[0].clf_rows) + list(levels[0].barrier_rows)
        u_ref = cvxpy_level(levels[1], obj, lo, hi, carried, u1)
        ours, ref = level_cost(levels[1], obj, res.u), level_cost(levels[1], obj, u_ref)
        assert abs(ours - ref) <= 1e-5 * (1 + abs(ref))


@pytest.mark.parametrize("backend", BACKENDS)
def test_preserved_outputs_are_kept_and_match_cvxpy(backend):
    """Level 1 with task rows T (6 outputs): level 2 keeps T u2 = T u1 and is optimal.

    Level 1 keeps 3 of its barrier rows: with all 18 carried at their level-1 values
    (3.64) and T fixed, level 2 is left a pointed cone and cannot move at all.
    """
    rng = np.random.default_rng(21)

    def case():
        levels, obj, u_prev = random_case(rng, n_soft=2)
        top = levels[0]
        levels[0] = Level(top.clf_rows, top.barrier_rows[:3], rng.normal(size=(6, M)))
        return levels, obj, u_prev

    hqp = HierarchicalQP(M, shapes_of(case()[0]), U_MAX, DU_MAX, backend=backend)
    assert hqp.shapes[0].n_task == 6
    moved = 0
    for _ in range(15):
        levels, obj, u_prev = case()
        res = hqp.solve(levels, obj, u_prev)
        assert res.rung == 0, res.message
        lo, hi = hqp.box(u_prev)
        u1 = np.clip(res.levels[0].z[:M], lo, hi)
        T = levels[0].task_rows
        assert np.all(np.abs(T @ (res.u - u1)) <= 1e-6 * (1 + np.abs(T @ u1)))
        carried = list(levels[0].clf_rows) + list(levels[0].barrier_rows)
        u_ref = cvxpy_level(levels[1], obj, lo, hi, carried, u1, carried_outputs=T)
        ours, ref = level_cost(levels[1], obj, res.u), level_cost(levels[1], obj, u_ref)
        assert abs(ours - ref) <= 1e-5 * (1 + abs(ref))
        moved += np.linalg.norm(res.u - u1) > 1e-4 * (1 + np.linalg.norm(u1))
    assert moved >= 3  # level 2 acts in the null space of T, so the check is not vacuous


@pytest.mark.parametrize("n_levels", [2, 3])
def test_lower_levels_never_worsen_higher_levels(n_levels):
    rng = np.random.default_rng(12 + n_levels)
    levels, _, _ = random_case(rng, n_levels, n_soft=2)
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX)
    improved = 0
    for _ in range(40):
        levels, obj, u_prev = random_case(rng, n_levels, n_soft=2)
        res = hqp.solve(levels, obj, u_prev)
        assert res.rung == 0, res.message
        lo, hi = hqp.box(u_prev)
        us = [np.clip(r.z[:M], lo, hi) for r in res.levels]
        np.testing.assert_array_equal(us[-1], res.u)
        assert np.all(res.u >= lo) and np.all(res.u <= hi)
        for n in range(1, n_levels):
            before, after = us[n - 1], us[n]
            for level in levels[:n]:
                for r in level.clf_rows:
                    assert r.a @ after <= r.a @ before + 1e-6 * (1 + abs(r.a @ before))
                for r in level.barrier_rows:
                    assert r.a @ after >= r.a @ before - 1e-6 * (1 + abs(r.a @ before))
            gain = level_cost(levels[n], obj, before) - level_cost(levels[n], obj, after)
            assert gain >= -1e-6 * (1 + abs(level_cost(levels[n], obj, before)))
            improved += gain > 1e-6 * (1 + abs(level_cost(levels[n], obj, before)))
    # About 45% of these random cases leave room below level 1 (20 carried rows and
    # the rate box in 15 dimensions); the rest return u*_{n-1} unchanged.
    assert improved >= 10 * (n_levels - 1)


def test_hard_barriers_hold_at_level_one():
    rng = np.random.default_rng(14)
    levels, _, _ = random_case(rng)
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX)
    for _ in range(20):
        levels, obj, u_prev = random_case(rng)
        res = hqp.solve(levels, obj, u_prev)
        for r in levels[0].barrier_rows:
            assert r.a @ res.u >= r.b - 1e-6 * (1 + abs(r.b))


def test_stacked_hard_rows_solve_exactly_as_their_barrier_rows():
    # a HardBarrierLevel is the same QP as a Level of BarrierRow(a[i], b[i]): same answer
    # bit for bit (feasible and infeasible cases, one level and under a CLF level)
    rng = np.random.default_rng(21)
    solved = 0
    for case in range(12):
        levels, obj, u_prev = random_case(rng)
        rows = list(levels[0].barrier_rows)
        if case % 3 == 2:  # contradictory rows: infeasible
            rows[:2] = contradictory_rows(rng, "c")
        a = np.array([r.a for r in rows])
        b = np.array([r.b for r in rows])
        names = tuple(r.name for r in rows)
        above = [Level(levels[0].clf_rows)]
        for head in ([], above):
            ref_levels = [*head, Level((), tuple(rows))]
            new_levels = [*head, HardBarrierLevel(a, b, names)]
            assert shapes_of(ref_levels) == shapes_of(new_levels)
            ref = HierarchicalQP(M, shapes_of(ref_levels), U_MAX, DU_MAX).solve(
                ref_levels, obj, u_prev
            )
            new = HierarchicalQP(M, shapes_of(new_levels), U_MAX, DU_MAX).solve(
                new_levels, obj, u_prev
            )
            assert (new.rung, new.status) == (ref.rung, ref.status)
            assert np.array_equal(new.u, ref.u)
            assert new.slacks == ref.slacks
        # the answer-only path of a single hard level: the same u and status bit for bit
        fast = HierarchicalQP(M, [LevelShape(0, 18)], U_MAX, DU_MAX, soften=False)
        full = HierarchicalQP(M, [LevelShape(0, 18)], U_MAX, DU_MAX, soften=False)
        u, status = fast.solve_hard_level(a, b, obj, u_prev)
        ref = full.solve([HardBarrierLevel(a, b)], obj, u_prev)
        assert status == ref.status
        assert (u is None) == (ref.rung > 0)
        assert u is None or np.array_equal(u, ref.u)
        solved += u is not None
    assert 0 < solved < 12
    with pytest.raises(ConfigurationError, match="soften"):
        HierarchicalQP(M, [LevelShape(0, 18)], U_MAX, DU_MAX).solve_hard_level(a, b, obj, u_prev)
    with pytest.raises(QPError):
        HierarchicalQP(
            M, [LevelShape(0, 2)], U_MAX, DU_MAX, soften=False, raise_on_failure=True
        ).solve_hard_level(np.vstack([a[0], -a[0]]), np.ones(2), obj, u_prev)
    single = SingleLevelQP(M, LevelShape(0, 18), U_MAX, DU_MAX)
    res = single.solve(HardBarrierLevel(a, b, names), obj, u_prev)
    assert res.u.shape == (M,)
    with pytest.raises(InputShapeError, match="names"):
        single.solve(HardBarrierLevel(a, b, names[:3]), obj, u_prev)
    with pytest.raises(InputShapeError, match="barrier rows a"):
        single.solve(HardBarrierLevel(a[:, :-1], b), obj, u_prev)
    with pytest.raises(NonFiniteError):
        single.solve(HardBarrierLevel(a, np.full(18, np.nan)), obj, u_prev)


def contradictory_rows(rng, name):
    a = rng.normal(size=M)
    return [BarrierRow(a, 1.0, None, f"{name}+"), BarrierRow(-a, 1.0, None, f"{name}-")]


def test_infeasible_lower_level_keeps_higher_solution():
    rng = np.random.default_rng(15)
    levels, obj, u_prev = random_case(rng)
    levels[1] = Level(levels[1].clf_rows, contradictory_rows(rng, "x"))
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX)
    res = hqp.solve(levels, obj, u_prev)
    alone = HierarchicalQP(M, shapes_of(levels[:1]), U_MAX, DU_MAX).solve(levels[:1], obj, u_prev)
    assert res.rung == 1 and res.status == "dropped_lower_levels"
    assert res.dropped_levels == (1,)
    assert not res.levels[1].solved and res.slacks[1] == {}
    np.testing.assert_allclose(res.u, alone.u, atol=1e-9)
    with pytest.raises(QPError) as err:
        HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX, raise_on_failure=True).solve(
            levels, obj, u_prev
        )
    assert "Infeasible" in err.value.status and err.value.data["level"] == 1


def test_infeasible_first_level_softens_barriers():
    rng = np.random.default_rng(16)
    levels, obj, u_prev = random_case(rng)
    levels[0] = Level(
        levels[0].clf_rows, list(levels[0].barrier_rows[:16]) + contradictory_rows(rng, "x")
    )
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX)
    res = hqp.solve(levels, obj, u_prev)
    assert res.rung == 2 and res.status == "softened_level_1"
    slack = res.slacks[0]
    assert slack["x+"] + slack["x-"] >= 2.0 - 1e-6  # a u >= 1 and -a u >= 1 need total slack 2
    assert abs(slack["h0"]) < 1e-3
    lo, hi = hqp.box(u_prev)
    assert np.all(res.u >= lo) and np.all(res.u <= hi)
    with pytest.raises(QPError) as err:
        HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX, raise_on_failure=True).solve(
            levels, obj, u_prev
        )
    assert err.value.data["level"] == 0 and not err.value.data["softened"]


def test_without_softening_an_infeasible_first_level_holds_the_input():
    rng = np.random.default_rng(16)
    levels, obj, u_prev = random_case(rng)
    levels[0] = Level(
        levels[0].clf_rows, list(levels[0].barrier_rows[:16]) + contradictory_rows(rng, "x")
    )
    for confirm in (True, False):
        hqp = HierarchicalQP(
            M, shapes_of(levels), U_MAX, DU_MAX, soften=False, confirm_infeasible=confirm
        )
        res = hqp.solve(levels, obj, u_prev)
        assert res.rung == 3 and res.status == hq.STATUS_HELD
        assert hqp._soft_qp is None  # the softened QP was never built


def test_total_failure_holds_previous_input(monkeypatch):
    rng = np.random.default_rng(17)
    levels, obj, _ = random_case(rng)
    u_prev = np.full(M, 70.0)  # outside the input box: held input is clipped into it
    failed = QPResult(None, "NumericalError", False, 0.0, 0, np.inf, "test")
    monkeypatch.setattr(hq.DenseQP, "solve_problem", lambda self, pr, check=True: failed)
    res = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX).solve(levels, obj, u_prev)
    assert res.rung == 3 and res.status == "held_previous_input"
    assert res.dropped_levels == (0, 1)
    np.testing.assert_array_equal(res.u, np.full(M, U_MAX))


def test_rate_bound_and_input_box_are_joined():
    hqp = HierarchicalQP(2, [(0, 0, 0)], u_max=[1.0, 5.0], du_max=0.5)
    lo, hi = hqp.box(np.array([0.8, -9.0]))
    np.testing.assert_allclose(lo, [0.3, -5.0])
    np.testing.assert_allclose(hi, [1.0, -5.0])
    res = hqp.solve([Level()], Objective(np.eye(2), np.array([10.0, -10.0])), [0.8, -9.0])
    np.testing.assert_allclose(res.u, [0.3, -5.0], atol=2 * BOX_MARGIN)


def test_objective_from_virtual_input_is_norm_of_mu():
    rng = np.random.default_rng(18)
    A, b, u = rng.normal(size=(14, M)), rng.normal(size=14), rng.normal(size=M)
    obj = Objective.from_virtual_input(A, b)
    assert u @ obj.H @ u + obj.c @ u + b @ b == pytest.approx(np.sum((A @ u + b) ** 2))


def test_configuration_and_input_errors():
    rng = np.random.default_rng(19)
    levels, obj, u_prev = random_case(rng)
    hqp = HierarchicalQP(M, shapes_of(levels), U_MAX, DU_MAX)
    with pytest.raises(ConfigurationError, match="rows"):
        hqp.solve([Level(levels[0].clf_rows[:1], levels[0].barrier_rows), levels[1]], obj, u_prev)
    with pytest.raises(ConfigurationError, match="levels"):
        hqp.solve(levels[:1], obj, u_prev)
    bad_a = CLFRow(np.ones(M + 1), 0.0, 1.0)
    with pytest.raises(InputShapeError, match="level 1 CLF"):
        hqp.solve([levels[0], Level([bad_a, levels[1].clf_rows[1]])], obj, u_prev)
    nan_row = BarrierRow(np.full(M, np.nan), 0.0)
    with pytest.raises(NonFiniteError):
        hqp.solve(
            [Level(levels[0].clf_rows, [nan_row, *levels[0].barrier_rows[1:]]), levels[1]],
            obj,
            u_prev,
        )
    with pytest.raises(InputShapeError, match="u_prev"):
        hqp.solve(levels, obj, np.zeros(M - 1))
    with pytest.raises(InputShapeError, match="H"):
        hqp.solve(levels, Objective(np.eye(M - 1), np.zeros(M)), u_prev)
    negative = CLFRow(np.ones(M), 0.0, -1.0)
    with pytest.raises(ParameterError, match="CLF weights"):
        hqp.solve(
            [Level([negative, levels[0].clf_rows[1]], levels[0].barrier_rows), levels[1]],
            obj,
            u_prev,
        )
    with pytest.raises(ParameterError, match="u_max"):
        HierarchicalQP(M, [(1, 0, 0)], -1.0)
    with pytest.raises(ConfigurationError):
        HierarchicalQP(M, [], U_MAX)
