r"""Rate-aware barrier rows: a sampled relative-degree-3 ECBF for rate-bounded inputs.

Why. The ECBF row of :class:`~aiauv_gym.control.barriers.base.Barrier` is a condition
on :math:`\ddot h = L_f^2 h + a\,u` (relative degree 2 in u). When the input can only
change by :math:`\Delta u_{\max}` per control step, that row lets an agent build up
an input towards a limit (say a joint torque) that cannot be reversed in time: the
rows of several barriers then have no common solution inside the rate box, the QP
falls back and the barrier is crossed.

State. Treat the held input as part of the state, :math:`z_k = (x_k, u_{k-1})`, and
the new input :math:`u_k` (equivalently its change) as the decision. With

.. math::
    \psi(x, u) = \ddot h = L_f^2 h(x) + a(x)\,u, \qquad a = J_h M^{-1} B,

:math:`h` has relative degree 3 in the rate :math:`\dot u`: along a step with u held,
:math:`h^{(3)} = \phi = \nabla_x \psi \cdot \dot x`. The drift :math:`\phi` is a
forward difference of :math:`\psi` along the flow under the held input,

.. math::
    \phi \approx \big(\psi(x + \epsilon \dot x, u_{k-1}) - \psi(x, u_{k-1})\big)/\epsilon,
    \qquad \dot x = f(x) + g(x) u_{k-1},

i.e. one extra :func:`~aiauv_gym.control.context.build_context`, shared by every
barrier (:math:`\dot x` comes from the context for free).

Barrier chain (high-order CBF, poles :math:`p_1, p_2, p_3 > 0`, :math:`\tilde h` = h
minus the barrier's ``tightening``):

.. math::
    \psi_1 = \dot h + p_1 \tilde h, \qquad
    \psi_2 = \dot\psi_1 + p_2 \psi_1 = \ddot h + (p_1 + p_2)\dot h + p_1 p_2 \tilde h.

If :math:`\psi_2(t) \ge 0` for all t and :math:`\psi_1, \tilde h \ge 0` at the start,
then :math:`\psi_1 \ge 0` and :math:`\tilde h \ge 0` for all t (each is the solution of
a stable first-order ODE driven by a non-negative term). :math:`\psi_2` contains
:math:`\ddot h`, which jumps by :math:`a (u_k - u_{k-1})` when the input switches,
so the condition is imposed on the sampled system at the two instants that bound a
zero-order-hold step:

* just after the switch: :math:`\psi_2(t_k^+) \ge 0`;
* one step ahead: :math:`\psi_2(t_{k+1}) \ge e^{-p_3 \Delta t}\, \psi_2(t_k)`, a
  discrete exponential CBF, with the step predicted by the Taylor expansion
  :math:`h^{(3)} = \phi` (:math:`\tilde h_{k+1} = \tilde h + \Delta t \dot h +
  \tfrac{\Delta t^2}{2}\psi^+ + \tfrac{\Delta t^3}{6}\phi`, and so on).

Both are affine in :math:`\psi^+ = \psi(x_k, u_k)` with positive coefficients, so they
merge into one lower bound :math:`\psi^+ \ge \psi_{\text{req}}` and one row per scalar
barrier, in units of :math:`\ddot h`:

.. math:: a\, u_k \;\ge\; a\, u_{k-1} + \psi_{\text{req}} - \psi(x_k, u_{k-1}).

Why it helps under a rate bound. :math:`\psi_2 \ge 0` bounds :math:`\ddot h` (the input
itself) by the state, so an input towards a limit is taken back while the barrier
still has room, at most one rate step at a time, instead of being demanded all at
once. The one-step condition is a decay *ratio*, which a rate-limited input can always
follow while :math:`\psi_2` is far from zero. (A condition like
:math:`\psi_2(t_k^+) \ge e^{-p_3 \Delta t}\psi_2(t_k)` instead of the first bullet would
make the windows of a joint's lower and upper limit so narrow that the drift alone
empties them; measured, it caused more fallbacks.)

What is not guaranteed. The rate bound is an input bound of the augmented system and
:math:`|u| \le u_{\max}` a state bound; neither enters the chain, the Taylor step
ignores how :math:`\phi` changes with :math:`u_k` (fast, damped joint modes make that
visible at 0.1 s), and rows of different barriers compete for the same inputs. So a
QP can still be infeasible (the hierarchy's fallback ladder applies) and h can dip by a
few hundredths, which the filter's ``tightening`` margins absorb. The default poles
(1, 2, 6) [1/s] were the best of (1, 2, 3), (2, 3, 4), (1, 2, 6), (2, 4, 8) on the
worst-case agents of ``tests/test_safety_filter.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numba import njit

from aiauv_gym.control.barriers.actuation import ActuationIndexBarrier
from aiauv_gym.control.barriers.base import Barrier, BarrierOutput
from aiauv_gym.control.barriers.joint_limits import JointLimitBarriers
from aiauv_gym.control.barriers.obstacle import SphereObstacleBarrier
from aiauv_gym.control.context import ControlContext, build_context
from aiauv_gym.control.hierarchy import BarrierRow
from aiauv_gym.errors import NonFiniteError, ParameterError
from aiauv_gym.model import AIAUV, packed
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import kinematics as kin
from aiauv_gym.model.actuation import actuation_index_directional_kernel
from aiauv_gym.model.dynamics import kinematic_rates


def robust_rows(
    a: np.ndarray, b: np.ndarray, drift: np.ndarray, n_thrusters: int, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    r"""The rows ``a u >= b`` made robust to a relative error ``mu`` of the accelerations.

    Each row is ``psi(x, u) = d + a u >= psi_req`` with ``b = psi_req - d`` (``d`` its
    drift :math:`L_f^2 h`). The plant's is ``d' + f_T a_T u_T + f_\tau a_\tau u_\tau``
    (thruster and joint-torque columns) with ``f_T, f_tau in [1 - mu, 1 + mu]`` and
    ``|d' - d| <= mu |d|``: linear in ``(f_T, f_tau)``, so it holds for all of them
    iff at the four vertices, with the drift at its worst:
    ``f_T a_T u_T + f_tau a_tau u_tau >= b + mu |d|``.

    Args:
        a: Rows, shape (r, m) (the first ``n_thrusters`` columns the thrusters').
        b: Bounds, shape (r,).
        drift: ``d`` per row, shape (r,).
        n_thrusters: Number of thruster columns.
        mu: Relative error, in [0, 1).

    Returns:
        ``(a4, b4)`` of shape (4r, m) and (4r,): row i's vertices at ``4i .. 4i+3``.
    """
    if not 0.0 <= mu < 1.0:
        raise ParameterError(f"row uncertainty must be in [0, 1), got {mu}")
    a4 = np.repeat(a, 4, axis=0)
    b4 = np.repeat(b + mu * np.abs(drift), 4)
    for v, (ft, fq) in enumerate(
        ((1 - mu, 1 - mu), (1 - mu, 1 + mu), (1 + mu, 1 - mu), (1 + mu, 1 + mu))
    ):
        a4[v::4, :n_thrusters] *= ft
        a4[v::4, n_thrusters:] *= fq
    return a4, b4


class RateAwareECBF:
    """Build sampled relative-degree-3 ECBF rows for any :class:`Barrier` (module doc).

    Args:
        model: The vehicle model (for the context along the flow).
        dt: Control period over which the input is held [s].
        poles: Poles p_1, p_2, p_3 > 0 of the barrier chain [1/s].
        eps: Time step of the finite difference of psi along the flow [s].

    Raises:
        ParameterError: For a non-positive ``dt`` or ``eps`` or bad poles.
    """

    def __init__(
        self,
        model: AIAUV,
        dt: float,
        poles: Sequence[float] = (1.0, 2.0, 6.0),
        eps: float = 1e-3,
    ) -> None:
        if not (dt > 0 and np.isfinite(dt) and eps > 0 and np.isfinite(eps)):
            raise ParameterError(f"dt and eps must be positive and finite, got {dt}, {eps}")
        p = np.asarray(poles, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(p <= 0):
            raise ParameterError(f"need three finite poles > 0, got {poles}")
        self.model = model
        self.dt = float(dt)
        self.eps = float(eps)
        self.poles = (float(p[0]), float(p[1]), float(p[2]))
        self._plan_barriers: list[Barrier] = []
        self._plan: tuple | None = None

    def flow_context(
        self,
        ctx: ControlContext,
        u: np.ndarray,
        context_fn: Callable[[np.ndarray, float], ControlContext] | None = None,
    ) -> ControlContext:
        """Context at ``x + eps * x_dot`` with ``x_dot = f(x) + g(x) u``.

        ``context_fn(x, t)`` builds it (default: ``build_context(self.model, x, t)``);
        pass the builder of ``ctx`` when that carries more than the model (a
        disturbance estimate), or the difference along the flow sees a jump.
        """
        zeta_dot = ctx.terms.zeta_drift + ctx.terms.zeta_input @ u
        x_dot = np.concatenate([kinematic_rates(ctx.x, self.model.n_joints), zeta_dot])
        x_eps, t_eps = ctx.x + self.eps * x_dot, ctx.t + self.eps
        if context_fn is None:
            return build_context(self.model, x_eps, t_eps)
        return context_fn(x_eps, t_eps)

    def rows(
        self,
        barriers: Sequence[Barrier],
        ctx: ControlContext,
        u_prev: np.ndarray,
        outputs: Sequence[BarrierOutput] | None = None,
        context_fn: Callable[[np.ndarray, float], ControlContext] | None = None,
        uncertainty: float | None = None,
    ) -> list[BarrierRow]:
        """The rate-aware rows ``a . u >= b`` of every barrier, in order.

        Args:
            barriers: The barriers (their ``tightening`` and ``slack_weight`` apply).
            ctx: Context at the current state.
            u_prev: Input held over the previous step [N, N m]. Shape (m,).
            outputs: ``barrier.output(ctx)`` of each barrier, if already computed.
            context_fn: Builder of the context along the flow (:meth:`flow_context`).
            uncertainty: A relative error ``mu`` of the model's accelerations: the
                row ``psi(x, u) = L_f^2 h + a u >= psi_req`` must hold for the
                thrusters' part of ``a u`` and the joint torques' part each scaled by
                any factor in ``[1 - mu, 1 + mu]`` and the drift ``L_f^2 h`` off by
                ``mu |L_f^2 h|``: linear in the two factors, so its four vertices
                (:func:`robust_rows`). ``None``: the nominal rows.

        Returns:
            One :class:`BarrierRow` per scalar barrier (four with ``uncertainty``,
            per barrier in a row); a = J_h M^-1 B, b in units of h_ddot.
        """
        u_prev = np.asarray(u_prev, dtype=np.float64)
        outs = [b.output(ctx) for b in barriers] if outputs is None else list(outputs)
        ctx_eps = self.flow_context(ctx, u_prev, context_fn)
        outs_eps = [b.output(ctx_eps) for b in barriers]
        # Stack every scalar barrier so the algebra below runs once, vectorised.
        jac = np.vstack([o.jacobian for o in outs])
        a, lf2 = ctx.input_output(jac, np.concatenate([o.drift for o in outs]))
        zeta_dot_eps = ctx_eps.terms.zeta_drift + ctx_eps.terms.zeta_input @ u_prev
        jac_eps = np.vstack([o.jacobian for o in outs_eps])
        drift_eps = np.concatenate([o.drift for o in outs_eps])
        h = np.concatenate([o.h - b.tightening for b, o in zip(barriers, outs, strict=True)])
        h_dot = np.concatenate([o.h_dot for o in outs])
        b_all = _row_bounds(
            a,
            lf2,
            u_prev,
            jac_eps,
            zeta_dot_eps,
            drift_eps,
            h,
            h_dot,
            self.eps,
            self.dt,
            *self.poles,
        )
        if uncertainty is not None:
            n_thr = ctx.terms.B.shape[1] - self.model.n_joints
            a, b_all = robust_rows(a, b_all, lf2, n_thr, float(uncertainty))
        per = 1 if uncertainty is None else 4
        rows: list[BarrierRow] = []
        k = 0
        for barrier in barriers:
            rows.extend(
                BarrierRow(a[r], float(b_all[r]), barrier.slack_weight, barrier.names[i])
                for i in range(barrier.size)
                for r in range(per * (k + i), per * (k + i + 1))
            )
            k += barrier.size
        return rows

    def stacked_rows(
        self, barriers: Sequence[Barrier], ctx: ControlContext, u_prev: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The rows of :meth:`rows` as arrays ``(a, b)``: ``a @ u >= b`` row by row.

        For the safety filter's barrier set (any number of
        :class:`SphereObstacleBarrier`, then one :class:`ActuationIndexBarrier` of this
        model, then one :class:`JointLimitBarriers`) the whole chain (both barrier
        evaluations, the context along the flow, the bounds) is one compiled kernel,
        equal to :meth:`rows` to round-off (``tests/test_safety_filter.py``); other
        barrier sets take :meth:`rows` and stack it.

        Args:
            barriers: The barriers, in order.
            ctx: Context at the current state.
            u_prev: Input held over the previous step [N, N m]. Shape (m,).

        Returns:
            ``a`` of shape (k, m) and ``b`` of shape (k,), k scalar barriers in order.

        Raises:
            NonFiniteError: If the rows are not finite (a state outside the model's range).
        """
        plan = self._compiled_plan(barriers)
        u_prev = np.ascontiguousarray(u_prev, dtype=np.float64)
        if plan is None:
            rows = self.rows(barriers, ctx, u_prev)
            return np.array([r.a for r in rows]), np.array([r.b for r in rows])
        centers, clearances, sigma_min, limits = plan
        terms = ctx.terms
        a, b = _stacked_rows_kernel(
            self.model.packed_params,
            self.model.ee_offset,
            ctx.x,
            terms.zeta_input,
            terms.zeta_drift,
            ctx.ee_position,
            ctx.ee_rotation,
            ctx.ee_jacobian,
            ctx.ee_twist,
            ctx.ee_bias_acc,
            u_prev,
            centers,
            clearances,
            sigma_min,
            limits,
            self.eps,
            self.dt,
            *self.poles,
        )
        if not (np.isfinite(b).all() and np.isfinite(a).all()):
            raise NonFiniteError("rate-aware barrier rows are not finite at this state")
        return a, b

    def _compiled_plan(self, barriers: Sequence[Barrier]) -> tuple | None:
        """Packed data of a barrier set the compiled kernel covers, else ``None``."""
        if len(barriers) == len(self._plan_barriers) and all(
            b is c for b, c in zip(barriers, self._plan_barriers, strict=True)
        ):
            return self._plan
        self._plan_barriers, self._plan = list(barriers), None
        k = len(barriers) - 2
        n = self.model.n_joints
        obstacles, index, joints = barriers[:k], barriers[k : k + 1], barriers[k + 1 :]
        if (
            k >= 0
            and all(type(b) is SphereObstacleBarrier for b in obstacles)
            and type(index[0]) is ActuationIndexBarrier
            and index[0].packed_params is self.model.packed_params
            and type(joints[0]) is JointLimitBarriers
            and joints[0].n_joints == n
        ):
            # h - tightening enters the rows: fold each barrier's tightening into its offset
            centers = np.array([b.center for b in obstacles], dtype=np.float64).reshape(k, 3)
            clearances = np.array([b.clearance + b.tightening for b in obstacles], np.float64)
            jl = joints[0]
            limits = np.ascontiguousarray(jl.limits, dtype=np.float64) + np.array(
                [jl.tightening, -jl.tightening]
            )
            self._plan = (centers, clearances, index[0].sigma_min + index[0].tightening, limits)
        return self._plan

    def required_psi(
        self, h: np.ndarray, h_dot: np.ndarray, psi: np.ndarray, phi: np.ndarray
    ) -> np.ndarray:
        r"""Smallest :math:`\psi^+ = \ddot h(t_k^+)` meeting both sampled conditions.

        Args:
            h: Tightened barrier values :math:`\tilde h`. Shape (k,).
            h_dot: :math:`\dot h`. Shape (k,).
            psi: :math:`\ddot h` under the held input :math:`u_{k-1}`. Shape (k,).
            phi: :math:`h^{(3)}` along the flow under :math:`u_{k-1}`. Shape (k,).
        """
        args = (np.asarray(v, dtype=np.float64) for v in (h, h_dot, psi, phi))
        return _required_psi(*args, self.dt, *self.poles)


@njit(cache=True, nogil=True)
def _required_psi(h, h_dot, psi, phi, t, p1, p2, p3):  # pragma: no cover - compiled
    """Kernel of :meth:`RateAwareECBF.required_psi`."""
    c1, c0 = p1 + p2, p1 * p2
    coef = 1.0 + c1 * t + c0 * t**2 / 2.0
    decay = np.exp(-p3 * t)
    out = np.empty(h.shape[0])
    for i in range(h.shape[0]):
        chain = psi[i] + c1 * h_dot[i] + c0 * h[i]
        after_switch = -c1 * h_dot[i] - c0 * h[i]
        h_next = h[i] + t * h_dot[i] + t**3 / 6.0 * phi[i]  # minus the (t^2 / 2) psi+ term
        hd_next = h_dot[i] + t**2 / 2.0 * phi[i]  # minus the t psi+ term
        rest = t * phi[i] + c1 * hd_next + c0 * h_next
        out[i] = max(after_switch, (decay * chain - rest) / coef)
    return out


@njit(cache=True, nogil=True)
def _row_bounds(
    a, lf2, u_prev, jac_eps, zeta_dot_eps, drift_eps, h, h_dot, eps, t, p1, p2, p3
):  # pragma: no cover - compiled
    """Right-hand sides ``a u_prev + psi_req - psi`` of every row (see :meth:`rows`).

    psi = L_f^2 h + a u_prev at x; psi_eps the same at x + eps x_dot; phi their
    forward difference.
    """
    psi = lf2 + a @ u_prev
    phi = (jac_eps @ zeta_dot_eps + drift_eps - psi) / eps
    return a @ u_prev + _required_psi(h, h_dot, psi, phi, t, p1, p2, p3) - psi


@njit(cache=True, nogil=True)
def _ee_from_head_into(vec, offset, out):  # pragma: no cover - compiled
    """``out = Ad^-1(A_e) vec`` (rows (v, omega)) for a column block or a twist."""
    out[:] = vec
    out[1] += offset * vec[5]
    out[2] -= offset * vec[4]


@njit(cache=True, nogil=True)
def _outputs_into(
    pk,
    x,
    rate,
    ee_pos,
    ee_rot,
    ee_jac,
    ee_twist,
    ee_bias,
    centers,
    clearances,
    sigma_min,
    limits,
    h,
    h_dot,
    jac,
    drift,
):  # pragma: no cover - compiled
    """The outputs of the filter's barriers (obstacles, index, joints) into the arrays.

    The arithmetic of ``SphereObstacleBarrier.output``, ``ActuationIndexBarrier.output``
    and ``JointLimitBarriers.output`` (``h`` already minus the tightening).
    """
    k = centers.shape[0]
    nd = ee_jac.shape[1]
    n = nd - 6
    v0, v1, v2 = ee_twist[0], ee_twist[1], ee_twist[2]
    w0, w1, w2 = ee_twist[3], ee_twist[4], ee_twist[5]
    p_dot = ee_rot @ ee_twist[:3]
    cr = np.empty(3)  # bias_acc + w x v, in the EE frame
    cr[0] = ee_bias[0] + (w1 * v2 - w2 * v1)
    cr[1] = ee_bias[1] + (w2 * v0 - w0 * v2)
    cr[2] = ee_bias[2] + (w0 * v1 - w1 * v0)
    acc_w = ee_rot @ cr
    jac_w = ee_rot @ ee_jac[:3]
    pp = p_dot @ p_dot
    for i in range(k):
        diff = ee_pos - centers[i]
        dist = max(np.sqrt(diff @ diff), 1e-9)
        nrm = diff / dist
        npd = nrm @ p_dot
        h[i] = dist - clearances[i]
        h_dot[i] = npd
        jac[i, :] = nrm @ jac_w
        drift[i] = nrm @ acc_w + (pp - npd**2) / dist
    sigma, grad, curvature = actuation_index_directional_kernel(pk, x[7 : 7 + n], rate)
    h[k] = sigma - sigma_min
    h_dot[k] = grad @ rate
    jac[k, :] = 0.0
    jac[k, 6:] = grad
    drift[k] = curvature
    for j in range(n):
        th = x[7 + j]
        h[k + 1 + j] = th - limits[j, 0]
        h[k + 1 + n + j] = limits[j, 1] - th
        h_dot[k + 1 + j] = rate[j]
        h_dot[k + 1 + n + j] = -rate[j]
        jac[k + 1 + j, :] = 0.0
        jac[k + 1 + n + j, :] = 0.0
        jac[k + 1 + j, 6 + j] = 1.0
        jac[k + 1 + n + j, 6 + j] = -1.0
        drift[k + 1 + j] = 0.0
        drift[k + 1 + n + j] = 0.0


@njit(cache=True, nogil=True)
def _stacked_rows_kernel(
    pk,
    offset,
    x,
    zeta_input,
    zeta_drift,
    ee_pos,
    ee_rot,
    ee_jac,
    ee_twist,
    ee_bias,
    u_prev,
    centers,
    clearances,
    sigma_min,
    limits,
    eps,
    t,
    p1,
    p2,
    p3,
):  # pragma: no cover - compiled
    """``(a, b)`` of :meth:`RateAwareECBF.stacked_rows` for the filter's barrier set.

    The outputs at x from the context's quantities, the context at
    ``x + eps x_dot`` (the arithmetic of :func:`build_context`: the model terms, the
    link twists, the end-effector frame), the outputs there, then :func:`_row_bounds`.
    """
    n = pk[packed.AXES].shape[0]
    nd = 6 + n
    nc = 7 + n
    nb = centers.shape[0] + 1 + 2 * n
    h = np.empty(nb)
    h_dot = np.empty(nb)
    jac = np.empty((nb, nd))
    drift = np.empty(nb)
    rate = np.ascontiguousarray(x[nc + 6 :])
    _outputs_into(
        pk,
        x,
        rate,
        ee_pos,
        ee_rot,
        ee_jac,
        ee_twist,
        ee_bias,
        centers,
        clearances,
        sigma_min,
        limits,
        h,
        h_dot,
        jac,
        drift,
    )
    a = jac @ zeta_input
    lf2 = jac @ zeta_drift + drift
    # the context along the flow under the held input
    x_dot = np.empty(x.shape[0])
    x_dot[:nc] = kinematic_rates(x, n)
    x_dot[nc:] = zeta_drift + zeta_input @ u_prev
    x_eps = x + eps * x_dot
    _, _, _, drift_e, input_e, links, poses = dyn.control_terms(x_eps, pk)
    zeta_e = np.ascontiguousarray(x_eps[nc:])
    rots = kin.joint_rotations(pk[packed.AXES], x_eps[7:nc].copy())
    _, link_acc = kin.link_twists(pk[packed.LENGTHS], pk[packed.AXES], rots, zeta_e)
    jac_e = np.empty((6, nd))
    _ee_from_head_into(links[n], offset, jac_e)
    head = poses[n]
    ee_pos_e = head[:3, 3] + offset * head[:3, 0]
    ee_rot_e = np.ascontiguousarray(head[:3, :3])
    bias_e = np.empty(6)
    _ee_from_head_into(link_acc[n], offset, bias_e)
    h_e = np.empty(nb)
    h_dot_e = np.empty(nb)
    jac_eps = np.empty((nb, nd))
    drift_eps = np.empty(nb)
    _outputs_into(
        pk,
        x_eps,
        np.ascontiguousarray(zeta_e[6:]),
        ee_pos_e,
        ee_rot_e,
        jac_e,
        jac_e @ zeta_e,
        bias_e,
        centers,
        clearances,
        sigma_min,
        limits,
        h_e,
        h_dot_e,
        jac_eps,
        drift_eps,
    )
    zeta_dot_eps = drift_e + input_e @ u_prev
    b = _row_bounds(a, lf2, u_prev, jac_eps, zeta_dot_eps, drift_eps, h, h_dot, eps, t, p1, p2, p3)
    return a, b
