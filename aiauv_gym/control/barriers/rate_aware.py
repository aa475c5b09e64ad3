r"""Rate-aware ECBF rows: barriers of relative degree 3 when the input rate is bounded.

Why. The ECBF row of :class:`~aiauv_gym.control.barriers.base.Barrier` is a condition
on :math:`\ddot h = L_f^2 h + a\,u` (relative degree 2 in u). When the input may only
change by :math:`\Delta u_{\max}` per control step, that row can demand an input the
rate bound cannot reach in time: a joint torque built up towards a limit cannot be
reversed before the limit, the QP goes infeasible and the barrier is crossed.

How. Treat the held input as part of the state and its rate
:math:`v = \dot u \approx (u_k - u_{k-1})/\Delta t` as the new input. With

.. math::
    \psi(x, u) = \ddot h = L_f^2 h(x) + a(x)\,u, \qquad a = J_h M^{-1} B,

the third derivative is :math:`h^{(3)} = \phi(x, u) + a(x)\,v` with the drift
:math:`\phi = \nabla_x \psi \cdot \dot x` (plus the small term
:math:`\dot a\,u`, which :math:`\phi` includes), here obtained by a forward difference
of :math:`\psi` along the flow under the held input :math:`u_{k-1}`:

.. math::
    \phi \approx \frac{\psi(x + \epsilon \dot x, u_{k-1}) - \psi(x, u_{k-1})}{\epsilon},
    \qquad \dot x = f(x) + g(x) u_{k-1}

(one extra :func:`~aiauv_gym.control.context.build_context`, shared by every
barrier; :math:`\dot x` itself comes from the context for free). The
relative-degree-3 ECBF condition

.. math::
    h^{(3)} \ge -k_0 \tilde h - k_1 \dot h - k_2 \ddot h, \qquad
    s^3 + k_2 s^2 + k_1 s + k_0 = (s + p_1)(s + p_2)(s + p_3),

with :math:`\tilde h = h - \text{tightening}`, is discretised implicitly over one
control period: :math:`v = (u - u_{k-1})/\Delta t` and the :math:`\ddot h` on the right
is taken *after* the switch, :math:`\psi(x, u) = \psi_{k-1} + a (u - u_{k-1})`. This
gives one row linear in u, written in units of :math:`\ddot h`,

.. math::
    a\,u \;\ge\; a\,u_{k-1} + \frac{-\phi - k_0 \tilde h - k_1 \dot h
        - k_2 \psi_{k-1}}{1/\Delta t + k_2},
    \qquad \psi_{k-1} = \psi(x, u_{k-1}).

Why this is the right condition. If every row holds, the exponential chain

.. math::
    \psi_1 = \dot h + p_1 \tilde h, \quad \psi_2 = \dot\psi_1 + p_2 \psi_1, \quad
    \dot\psi_2 + p_3 \psi_2 \ge 0

makes :math:`\{\psi_2 \ge 0\} \cap \{\psi_1 \ge 0\} \cap \{\tilde h \ge 0\}` forward
invariant (high-order CBF argument), and, unlike the relative-degree-2 row, the
constraint now bounds the *input itself* near the boundary: :math:`\psi_2 \ge 0`
is :math:`\ddot h \ge -(p_1 + p_2)\dot h - p_1 p_2 \tilde h`, so a torque towards a
limit is forced down while there is still room, at a rate the new input v (the rate
bound) can deliver. Braking is started early enough because the required jerk
:math:`a v` is what the row asks for, not an acceleration jump.

What is not guaranteed. The rate bound is now an input bound of the augmented system,
and the input bound :math:`|u| \le u_{\max}` a state bound; neither enters the
condition, so a QP can still become infeasible (the hierarchy's fallback ladder then
applies). Slow poles keep the demanded jerk small; the safety-filter tests measure the
fallback rate under worst-case agents. The default poles (1, 2, 3) [1/s] give
:math:`p \Delta t \le 0.3` for :math:`\Delta t = 0.1` s, well inside the range where
the implicit discrete loop is stable and close to the continuous one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aiauv_gym.control.barriers.base import Barrier, BarrierOutput
from aiauv_gym.control.context import ControlContext, build_context
from aiauv_gym.control.hierarchy import BarrierRow
from aiauv_gym.errors import ParameterError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.dynamics import kinematic_rates


def gains_from_poles(poles: Sequence[float]) -> tuple[float, float, float]:
    r"""``(k_0, k_1, k_2)`` of :math:`(s + p_1)(s + p_2)(s + p_3)`; every pole > 0 [1/s]."""
    p = np.asarray(poles, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or np.any(p <= 0):
        raise ParameterError(f"need three finite poles > 0, got {poles}")
    return float(p.prod()), float(p[0] * p[1] + p[0] * p[2] + p[1] * p[2]), float(p.sum())


class RateAwareECBF:
    """Build relative-degree-3 ECBF rows for any :class:`Barrier` (see the module doc).

    Args:
        model: The vehicle model (for the context along the flow).
        dt: Control period over which the input is held [s].
        poles: Poles p_1, p_2, p_3 > 0 of the barrier's closed loop [1/s].
        eps: Time step of the finite difference of psi along the flow [s].

    Raises:
        ParameterError: For a non-positive ``dt`` or ``eps`` or bad poles.
    """

    def __init__(
        self,
        model: AIAUV,
        dt: float,
        poles: Sequence[float] = (1.0, 2.0, 3.0),
        eps: float = 1e-3,
        check_lower: bool = False,
    ) -> None:
        if not (dt > 0 and np.isfinite(dt) and eps > 0 and np.isfinite(eps)):
            raise ParameterError(f"dt and eps must be positive and finite, got {dt}, {eps}")
        self.model = model
        self.dt = float(dt)
        self.eps = float(eps)
        self.poles = tuple(float(p) for p in poles)
        self.gains = gains_from_poles(self.poles)
        self.check_lower = bool(check_lower)

    def flow_context(self, ctx: ControlContext, u_prev: np.ndarray) -> ControlContext:
        """Context at ``x + eps * x_dot`` with ``x_dot = f(x) + g(x) u_prev``."""
        zeta_dot = ctx.terms.zeta_drift + ctx.terms.zeta_input @ u_prev
        x_dot = np.concatenate([kinematic_rates(ctx.x, self.model.n_joints), zeta_dot])
        return build_context(self.model, ctx.x + self.eps * x_dot, ctx.t + self.eps)

    def rows(
        self,
        barriers: Sequence[Barrier],
        ctx: ControlContext,
        u_prev: np.ndarray,
        outputs: Sequence[BarrierOutput] | None = None,
    ) -> list[BarrierRow]:
        """The rate-aware rows ``a . u >= b`` of every barrier, in order.

        Args:
            barriers: The barriers (their ``tightening`` and ``slack_weight`` apply).
            ctx: Context at the current state.
            u_prev: Input held over the previous step [N, N m]. Shape (m,).
            outputs: ``barrier.output(ctx)`` of each barrier, if already computed.

        Returns:
            One :class:`BarrierRow` per scalar barrier, a in units of h_ddot per input.
        """
        u_prev = np.asarray(u_prev, dtype=np.float64)
        outs = [b.output(ctx) for b in barriers] if outputs is None else list(outputs)
        ctx_eps = self.flow_context(ctx, u_prev)
        rows: list[BarrierRow] = []
        for barrier, out in zip(barriers, outs, strict=True):
            rows.extend(self._barrier_rows(barrier, out, ctx, ctx_eps, u_prev))
        return rows

    def _barrier_rows(
        self,
        barrier: Barrier,
        out: BarrierOutput,
        ctx: ControlContext,
        ctx_eps: ControlContext,
        u_prev: np.ndarray,
    ) -> list[BarrierRow]:
        a, psi = self.psi(out, ctx, u_prev)
        _, psi_eps = self.psi(barrier.output(ctx_eps), ctx_eps, u_prev)
        phi = (psi_eps - psi) / self.eps
        need = self.required_psi(out.h - barrier.tightening, out.h_dot, psi, phi)
        b = a @ u_prev + need - psi
        return [
            BarrierRow(a[i], float(b[i]), barrier.slack_weight, barrier.names[i])
            for i in range(barrier.size)
        ]

    def required_psi(
        self, h: np.ndarray, h_dot: np.ndarray, psi: np.ndarray, phi: np.ndarray
    ) -> np.ndarray:
        """Smallest h_ddot right after the switch that meets every sampled condition."""
        (p1, p2, p3), t = self.poles, self.dt
        c1, c0 = p1 + p2, p1 * p2
        g1, g2, g3 = (np.exp(-p * t) for p in (p1, p2, p3))
        chain2 = psi + c1 * h_dot + c0 * h
        # post-switch: psi2(t_k+) >= g3 psi2(t_k)
        need = g3 * chain2 - c1 * h_dot - c0 * h
        # one step ahead: psi2(t_k+1) >= g3 psi2(t_k), Taylor with h''' = phi
        h1 = h + t * h_dot + t**3 / 6 * phi
        hd1 = h_dot + t**2 / 2 * phi
        rest = t * phi + c1 * hd1 + c0 * h1
        coef = 1.0 + c1 * t + c0 * t**2 / 2
        need = np.maximum(need, (g3 * chain2 - rest) / coef)
        if self.check_lower:
            chain1 = h_dot + p1 * h
            rest1 = hd1 + p1 * h1
            need = np.maximum(need, (g2 * chain1 - rest1) / (t + p1 * t**2 / 2))
            need = np.maximum(need, (g1 * h - h1) / (t**2 / 2))
        return need

    @staticmethod
    def psi(
        out: BarrierOutput, ctx: ControlContext, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        r"""``(a, psi)``: :math:`a = J_h M^{-1} B` (shape (k, m)) and h_ddot under ``u``."""
        a, lf2 = ctx.input_output(out.jacobian, out.drift)
        return a, lf2 + a @ u
