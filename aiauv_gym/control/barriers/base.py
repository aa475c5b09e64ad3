r"""Set-based tasks as exponential control barrier functions (thesis 2.5.1, 5.2.4).

A barrier is a function h(x) of the configuration, safe where h >= 0, of relative
degree 2. Each barrier class implements one method, :meth:`Barrier.output`, giving
h, h_dot and ``h_ddot = J_h zeta_dot + d``; the base class turns that into the ECBF
row (5.28)-(5.32)

.. math::
    L_f^2 h + L_g L_f h\, u \ge -K_\alpha \xi, \quad \xi = (h, \dot h),

i.e. ``a . u >= b`` with ``a = J_h M^-1 B`` and
``b = -(J_h a_0 + d) - k_0 h - k_1 h_dot``. ``K_alpha = (k_0, k_1)`` are the
coefficients of the characteristic polynomial s^2 + k_1 s + k_0 of the barrier's
closed loop: the default (3, 4), the thesis's, places its poles at -1 and -3.
A class may hold several scalar barriers (the joint limits hold 2n).

``tightening`` makes the rows enforce h >= tightening, while :meth:`values`
and :meth:`output` keep reporting the true h. A small margin absorbs the sampling
error of a zero-order hold (the ECBF condition holds at the sampling instants, not
between them).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.hierarchy import BarrierRow
from aiauv_gym.errors import ParameterError


class BarrierOutput(NamedTuple):
    """Barrier values and derivative structure at one state.

    Attributes:
        h: Barrier values, safe where >= 0. Shape (k,).
        h_dot: Time derivatives. Shape (k,).
        jacobian: J_h with ``h_ddot = J_h zeta_dot + drift``. Shape (k, 6+n).
        drift: Input-free rest of h_ddot. Shape (k,).
    """

    h: np.ndarray
    h_dot: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray


class Barrier(ABC):
    """Base class of the ECBF set-based tasks.

    Args:
        names: One label per scalar barrier held.
        gains: K_alpha = (k_0, k_1) >= 0 (the ECBF gains on h and h_dot).
        slack_weight: ``None`` for hard rows (safety); a positive weight makes the
            rows soft (lower-priority set-based tasks, (3.65)).
        tightening: The rows enforce h >= tightening (same units as h); default 0.
    """

    def __init__(
        self,
        names: list[str],
        gains: tuple[float, float] = (3.0, 4.0),
        slack_weight: float | None = None,
        tightening: float = 0.0,
    ):
        k0, k1 = (float(g) for g in gains)
        if k0 <= 0 or k1 <= 0:
            raise ParameterError(f"ECBF gains must be positive, got {gains}")
        if slack_weight is not None and not slack_weight > 0:
            raise ParameterError(f"slack_weight must be positive or None, got {slack_weight}")
        if not (tightening >= 0 and np.isfinite(tightening)):
            raise ParameterError(f"tightening must be >= 0, got {tightening}")
        self.tightening = float(tightening)
        self.names = list(names)
        self.gains = (k0, k1)
        self.slack_weight = slack_weight

    @property
    def size(self) -> int:
        """Number of scalar barriers held."""
        return len(self.names)

    @abstractmethod
    def output(self, ctx: ControlContext) -> BarrierOutput:
        """Values and derivative structure at the context's state."""

    def values(self, ctx: ControlContext) -> np.ndarray:
        """H at the context's state. Shape (k,)."""
        return self.output(ctx).h

    def rows(self, ctx: ControlContext, out: BarrierOutput | None = None) -> list[BarrierRow]:
        """The ECBF rows ``a . u >= b`` for the QP."""
        out = self.output(ctx) if out is None else out
        a, lf2 = ctx.input_output(out.jacobian, out.drift)
        k0, k1 = self.gains
        b = -lf2 - k0 * (out.h - self.tightening) - k1 * out.h_dot
        return [
            BarrierRow(a[i], float(b[i]), self.slack_weight, self.names[i])
            for i in range(self.size)
        ]
