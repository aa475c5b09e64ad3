"""Finite-difference checks of every task's A, b and every barrier's Lie derivatives.

For a random state x and input u the model is integrated over +-h; the simulated
outputs give central differences of y_dot and y_ddot that must equal the task's
own y_dot and ``b + A u`` (and likewise h_dot and L_f^2 h + L_g L_f h u).
"""

import numpy as np
import pytest

from aiauv_gym.control.barriers import (
    ActuationIndexBarrier,
    JointLimitBarriers,
    SphereObstacleBarrier,
)
from aiauv_gym.control.context import build_context
from aiauv_gym.control.tasks import (
    BaseAttitudeTask,
    BasePositionTask,
    EndEffectorAttitudeTask,
    EndEffectorPositionTask,
    JointVelocityTask,
)
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.model.rotations import quat_from_axis_angle

H = 1e-4


def _random_state(model, rng):
    theta = rng.uniform(-0.8, 0.8, model.n_joints)
    q = rng.normal(size=4)
    zeta = rng.normal(scale=0.3, size=model.n_dof)
    return model.initial_state(
        p=rng.normal(size=3), q=q / np.linalg.norm(q), theta=theta, zeta=zeta
    )


def _items(model, rng):
    att = EndEffectorAttitudeTask()
    att.set_reference(
        quat_from_axis_angle(rng.normal(size=3), 0.7),
        rng.normal(size=3) * 0.2,
        rng.normal(size=3) * 0.1,
    )
    pos = EndEffectorPositionTask()
    pos.set_reference(rng.normal(size=3), rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1)
    base = BasePositionTask()
    base.set_reference(rng.normal(size=3), rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.1)
    base_att = BaseAttitudeTask()
    base_att.set_reference(
        quat_from_axis_angle(rng.normal(size=3), 0.5),
        rng.normal(size=3) * 0.2,
        rng.normal(size=3) * 0.1,
    )
    return {
        "tasks": [pos, att, base, base_att, JointVelocityTask(model.n_joints)],
        "barriers": [
            SphereObstacleBarrier(rng.normal(size=3) + 3.0, 0.3),
            ActuationIndexBarrier(model),
            JointLimitBarriers(model.params.joint_limits),
        ],
    }


def _advance_reference(task, dt):
    """Move a task's reference along its own velocity/acceleration (for FD in time)."""
    if isinstance(task, EndEffectorPositionTask | BasePositionTask):
        c = task.p_d, task.v_d, task.a_d
        task.set_reference(c[0] + c[1] * dt + 0.5 * c[2] * dt**2, c[1] + c[2] * dt, c[2])
        return c
    if isinstance(task, EndEffectorAttitudeTask):
        from aiauv_gym.model.rotations import quat_multiply, quat_to_rot

        c = task.q_d.copy(), task.omega_d.copy(), task.omega_dot_d.copy()
        r_d = quat_to_rot(c[0])
        w_body = r_d.T @ c[1]
        dw_body = r_d.T @ c[2]
        w_mid = w_body + 0.5 * dw_body * dt
        q_new = quat_multiply(
            c[0],
            quat_from_axis_angle(w_mid, np.linalg.norm(w_mid) * dt)
            if np.linalg.norm(w_mid) > 0
            else np.array([1.0, 0, 0, 0]),
        )
        task.set_reference(q_new, w_body + dw_body * dt, dw_body)
        return c
    return None


def _restore(task, saved):
    if saved is None:
        return
    if isinstance(task, EndEffectorAttitudeTask):
        from aiauv_gym.model.rotations import quat_to_rot

        r_d = quat_to_rot(saved[0])
        task.set_reference(saved[0], r_d.T @ saved[1], r_d.T @ saved[2])
    else:
        task.set_reference(*saved)


@pytest.mark.parametrize(
    "params", [VehicleParams.eelume(), VehicleParams.three_link()], ids=["eelume", "three_link"]
)
def test_task_and_barrier_terms_match_simulation(params):
    model = AIAUV(params)
    rng = np.random.default_rng(7)
    for _ in range(3):
        x0 = _random_state(model, rng)
        u = rng.uniform(-20, 20, model.n_inputs)
        items = _items(model, rng)
        # one-sided second-order differences from three forward points x0, x(h), x(2h)
        fine = AIAUV(params, max_substep=H / 8)
        x1 = fine.step(x0, u, H)
        x2 = fine.step(x1, u, H)
        ctxs = [build_context(model, s, k * H) for k, s in enumerate((x0, x1, x2))]
        for task in items["tasks"]:
            outs, saved = [], None
            for k, ctx in enumerate(ctxs):
                outs.append(task.output(ctx))
                if k < 2:
                    s = _advance_reference(task, H)
                    saved = saved if saved is not None else s
            _restore(task, saved)
            io = task.io_terms(ctxs[0])
            y = [o.y for o in outs]
            if task.relative_degree == 2:
                ydot_fd = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * H)
                np.testing.assert_allclose(outs[0].y_dot, ydot_fd, atol=2e-4, err_msg=task.name)
                yddot_fd = (y[0] - 2 * y[1] + y[2]) / H**2
                ydot = [o.y_dot for o in outs]
                yddot_fd2 = (-3 * ydot[0] + 4 * ydot[1] - ydot[2]) / (2 * H)
                pred = io.b + io.A @ u
                scale = 1.0 + np.abs(pred).max()
                np.testing.assert_allclose(pred, yddot_fd2, atol=2e-3 * scale, err_msg=task.name)
                np.testing.assert_allclose(pred, yddot_fd, atol=5e-2 * scale, err_msg=task.name)
            else:
                ydot_fd = (-3 * y[0] + 4 * y[1] - y[2]) / (2 * H)
                pred = io.b + io.A @ u
                np.testing.assert_allclose(
                    pred, ydot_fd, atol=2e-3 * (1 + np.abs(pred).max()), err_msg=task.name
                )
        for barrier in items["barriers"]:
            outs = [barrier.output(ctx) for ctx in ctxs]
            h = [o.h for o in outs]
            hdot_fd = (-3 * h[0] + 4 * h[1] - h[2]) / (2 * H)
            np.testing.assert_allclose(
                outs[0].h_dot,
                hdot_fd,
                atol=2e-4 * (1 + np.abs(hdot_fd).max()),
                err_msg=barrier.names[0],
            )
            hdot = [o.h_dot for o in outs]
            hddot_fd = (-3 * hdot[0] + 4 * hdot[1] - hdot[2]) / (2 * H)
            rows = barrier.rows(ctxs[0], outs[0])
            k0, k1 = barrier.gains
            pred = np.array(
                [
                    r.a @ u - r.b - k0 * outs[0].h[i] - k1 * outs[0].h_dot[i]
                    for i, r in enumerate(rows)
                ]
            )
            np.testing.assert_allclose(
                pred, hddot_fd, atol=2e-3 * (1 + np.abs(pred).max()), err_msg=barrier.names[0]
            )


def test_actuation_barrier_values_shortcut_equals_its_full_output():
    model = AIAUV()
    barrier = ActuationIndexBarrier(model)
    rng = np.random.default_rng(11)
    for _ in range(5):
        ctx = build_context(model, _random_state(model, rng))
        np.testing.assert_allclose(barrier.values(ctx), barrier.output(ctx).h, atol=1e-12)


@pytest.mark.parametrize("current", [False, True])
def test_compiled_context_is_the_model_methods_bit_for_bit(current):
    """build_context (one compiled call) equals its definition by the model's methods."""
    from aiauv_gym.control.context import _ee_from_head

    model = AIAUV(VehicleParams.chain(5)) if current else AIAUV()
    if current:
        model.set_current([0.3, -0.1, 0.05])
    rng = np.random.default_rng(12)
    for _ in range(10):
        x = _random_state(model, rng)
        ctx = build_context(model, x, 0.5)
        terms = model.terms(x)
        nc = model.n_config
        _, acc = model.link_twists(x[7:nc], x[nc:])
        offset = float(model.params.link_lengths[-1])
        jac_e = _ee_from_head(terms.link_jacobians[-1], offset)
        head = terms.link_poses[-1]
        for got, ref in zip(ctx.terms, terms, strict=True):
            assert np.array_equal(got, ref)
        assert np.array_equal(ctx.x, x) and ctx.t == 0.5
        assert np.array_equal(ctx.theta, x[7:nc]) and np.array_equal(ctx.zeta, x[nc:])
        assert np.array_equal(ctx.base_rotation, terms.link_poses[0, :3, :3])
        assert np.array_equal(ctx.ee_position, head[:3, 3] + offset * head[:3, 0])
        assert np.array_equal(ctx.ee_rotation, head[:3, :3])
        assert np.array_equal(ctx.ee_jacobian, jac_e)
        # summed left to right (vecops.matvec, as the batched projection), not by BLAS
        twist = np.array([sum(jac_e[r, k] * x[nc + k] for k in range(nc - 1)) for r in range(6)])
        assert np.array_equal(ctx.ee_twist, twist)
        assert np.allclose(ctx.ee_twist, jac_e @ x[nc:], rtol=0.0, atol=1e-12)
        assert np.array_equal(ctx.ee_bias_acc, _ee_from_head(acc[-1], offset))
