"""Conditioning of the task objective and the smooth CLF normalisation (issue 9).

The conditioned Hessian keeps the directions the objective sees, lifts the others to
a floor relative to its largest eigenvalue, and the controller hands the conditioned
objective to the last level only (by default).
"""

from __future__ import annotations

import numpy as np
import pytest

from aiauv_gym.control.conditioning import (
    CONDITIONINGS,
    check_conditioning,
    condition_objective,
    internal_force_basis,
)
from aiauv_gym.control.context import build_context
from aiauv_gym.control.controller import (
    CLFECBFController,
    ThesisGains,
    hierarchical_controller,
    n_task_controller,
    task_normalizations,
    thesis_tasks,
)
from aiauv_gym.control.tasks import EndEffectorPositionTask
from aiauv_gym.errors import ConfigurationError, ParameterError
from aiauv_gym.model import AIAUV, VehicleParams

THETA0 = np.array([np.pi / 6, 0.0] * 4)
BASE0 = np.array([1.43, 2.2, -10.0])


@pytest.fixture(scope="module")
def eelume() -> AIAUV:
    return AIAUV(VehicleParams.eelume())


@pytest.fixture(scope="module")
def thesis_objective(eelume):
    """H = A^T A of the thesis's four stacked tasks at the scenario's start, and B."""
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    ctx = build_context(eelume, x)
    tasks = thesis_tasks(eelume)
    A = np.vstack([t.io_terms(ctx).A for t in tasks[:4]])
    return A.T @ A, ctx.terms.B


def test_thesis_objective_is_nearly_singular(thesis_objective):
    """The measured cause: one zero eigenvalue (null space of B), several below 1e-3."""
    H, B = thesis_objective
    w = np.linalg.eigvalsh(H)
    assert abs(w[0]) < 1e-10 * w[-1]
    assert np.sum(w < 1e-3) >= 5 and w[-1] > 1.0
    n = internal_force_basis(B)
    assert n.shape == (15, 1)
    np.testing.assert_allclose(B @ n, 0.0, atol=1e-12)
    np.testing.assert_allclose(H @ n, 0.0, atol=1e-10)  # the objective cannot see it


@pytest.mark.parametrize("kappa", [1e-5, 1e-4, 1e-3])
def test_floor_lifts_only_the_unseen_directions(thesis_objective, kappa):
    H, _ = thesis_objective
    w, v = np.linalg.eigh(H)
    Hc = condition_objective(H, "floor", kappa)
    np.testing.assert_allclose(Hc, Hc.T, atol=1e-12)
    wc = np.linalg.eigvalsh(Hc)
    floor = kappa * w[-1]
    assert wc.min() >= floor * (1 - 1e-9)
    assert wc.max() / wc.min() <= (1 + 1e-9) / kappa
    seen = v[:, w > floor]
    # Directions above the floor keep exactly the thesis's cost, the others get the floor.
    np.testing.assert_allclose(seen.T @ Hc @ seen, seen.T @ H @ seen, atol=1e-10)
    unseen = v[:, w <= floor]
    np.testing.assert_allclose(unseen.T @ Hc @ unseen, floor * np.eye(unseen.shape[1]), atol=1e-10)


def test_other_modes(thesis_objective):
    H, B = thesis_objective
    top = np.linalg.eigvalsh(H)[-1]
    np.testing.assert_array_equal(condition_objective(H, "none", 1e-4), H)
    np.testing.assert_allclose(condition_objective(H, "ridge", 1e-4), H + 1e-4 * top * np.eye(15))
    np.testing.assert_allclose(
        condition_objective(H, "jacobi", 0.1), H + np.diag(0.1 * np.diag(H)), atol=1e-15
    )
    Hi = condition_objective(H, "internal_force", 1e-4, B)
    n = internal_force_basis(B)[:, 0]
    assert n @ Hi @ n == pytest.approx(top, rel=1e-9)  # the internal force costs lambda_max
    assert np.linalg.eigvalsh(Hi)[0] > 0  # strictly convex now
    with pytest.raises(ConfigurationError, match="needs the actuator matrix"):
        condition_objective(H, "internal_force", 1e-4)


def test_conditioning_arguments_are_checked(eelume):
    assert set(CONDITIONINGS) == {"none", "ridge", "floor", "internal_force", "jacobi"}
    with pytest.raises(ConfigurationError, match="conditioning must be one of"):
        check_conditioning("magic", 1e-4)
    for bad in (0.0, 1.0, -1e-4):
        with pytest.raises(ParameterError, match="kappa"):
            check_conditioning("floor", bad)
    tasks = thesis_tasks(eelume)
    with pytest.raises(ConfigurationError, match="condition_levels"):
        hierarchical_controller(eelume, tasks, condition_levels="first")


def test_controller_conditions_the_last_level_only(eelume):
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    ctx = build_context(eelume, x)
    tasks = thesis_tasks(eelume)
    ios = [t.io_terms(ctx) for t in tasks[:4]]
    A = np.vstack([io.A for io in ios])
    hier = hierarchical_controller(eelume, tasks, conditioning="floor", rate_penalty=0.0)
    o1, o2 = hier.objectives(ios, ctx)
    eye = hier.regularization * np.eye(15)
    np.testing.assert_allclose(o1.H, A.T @ A + eye, atol=1e-12)  # level 1: the thesis's cost
    w = np.linalg.eigvalsh(o2.H)
    assert w.max() / w.min() < 1.01e4  # level 2: conditioned (kappa 1e-4)
    np.testing.assert_allclose(o1.c, o2.c)
    every = hierarchical_controller(eelume, tasks, conditioning="floor", condition_levels="all")
    a1, a2 = every.objectives(ios, ctx)
    np.testing.assert_allclose(a1.H, a2.H)
    single = n_task_controller(eelume, tasks, conditioning="floor")
    (only,) = single.objectives(ios, ctx)
    assert np.linalg.eigvalsh(only.H).min() > 1e-5  # one level: it is the last
    plain = CLFECBFController(eelume, [list(tasks[:4])])
    (p,) = plain.objectives(ios, ctx)
    np.testing.assert_allclose(p.H, A.T @ A + 1e-8 * np.eye(15), atol=1e-12)  # class default


def test_smooth_normalisation_vanishes_with_the_error(eelume):
    """sqrt(V) rows keep a row of fixed size as the error shrinks (a relay); sqrt(V + V0) not."""
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    ctx = build_context(eelume, x)
    p0 = ctx.ee_position
    direction = np.array([0.6, -0.8, 0.0])
    scales = (1e-1, 1e-2, 1e-3, 2e-4)  # V stays above the sqrt rows' floor of 1e-8
    sizes, values = {}, []
    for mode in ("sqrt", "smooth", "none"):
        task = EndEffectorPositionTask(normalization=mode)
        norms = []
        for s in scales:
            task.set_reference(p0 - s * direction)
            norms.append(np.linalg.norm(task.clf_row(ctx).a))
            if mode == "none":
                values.append(task.clf.value(task.io_terms(ctx).eta))
        sizes[mode] = np.array(norms)
    assert sizes["sqrt"][-1] > 0.5 * sizes["sqrt"][0]  # does not shrink with the error
    assert sizes["smooth"][-1] < 0.3 * sizes["smooth"][1]  # shrinks below V0 ~ (1 mm)^2
    # The smooth row is the literal row over sqrt(V + V0), the sqrt row where V >> V0.
    v0 = EndEffectorPositionTask(normalization="smooth").value_offset
    np.testing.assert_allclose(sizes["smooth"], sizes["none"] / np.sqrt(np.array(values) + v0))
    np.testing.assert_allclose(sizes["smooth"][0], sizes["sqrt"][0], rtol=1e-3)
    with pytest.raises(ConfigurationError, match="clf_value_offset"):
        thesis_tasks(eelume, gains=ThesisGains(clf_value_offset=0.0))


def test_task_normalizations():
    assert task_normalizations("sqrt") == dict.fromkeys(
        ("ee_position", "ee_attitude", "base_position", "joint_velocity"), "sqrt"
    )
    with pytest.raises(ConfigurationError, match="exactly"):
        task_normalizations({"ee_position": "sqrt"})


def test_posture_task_output_and_placement(eelume):
    """theta - theta_d with y'' = theta'': A = [0 I] M^-1 B; lowest level of both controllers."""
    from aiauv_gym.control.tasks import JointPostureTask
    from aiauv_gym.scenario.runner import internal_force

    rng = np.random.default_rng(4)
    x = eelume.initial_state(p=BASE0, theta=THETA0)
    x[21:] = rng.normal(scale=0.1, size=8)
    ctx = build_context(eelume, x)
    task = JointPostureTask(8)
    task.set_reference(THETA0 + 0.1)
    io = task.io_terms(ctx)
    np.testing.assert_allclose(io.eta[:8], -0.1 * np.ones(8))
    np.testing.assert_allclose(io.eta[8:], x[21:])
    u = rng.normal(size=15)
    theta_ddot = eelume.dynamics(x, u)[21:]
    np.testing.assert_allclose(io.A @ u + io.b, theta_ddot, atol=1e-10)
    tasks = thesis_tasks(eelume, gains=ThesisGains(posture_epsilon=2.0, posture_weight=0.5))
    assert tasks.posture is not None and tasks.posture.weight == 0.5
    hier = hierarchical_controller(eelume, tasks)
    assert tasks.posture in hier.levels[-1] and tasks.posture not in hier.levels[0]
    assert tasks.posture in n_task_controller(eelume, tasks).levels[0]
    assert thesis_tasks(eelume).posture is None  # off by default
    # The internal force is u's component in null(B): zero for B^T w, all of n.
    B = ctx.terms.B
    assert internal_force(B, B.T @ rng.normal(size=14)) < 1e-10
    n = internal_force_basis(B)[:, 0]
    assert internal_force(B, 3.0 * n) == pytest.approx(3.0, rel=1e-9)
