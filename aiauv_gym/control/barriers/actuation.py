r"""Actuator singularity avoidance, thesis (5.13)-(5.19), h_2.

h = sigma_b(theta) - sigma_b,min with the actuation index sigma_b = det(B B^T).
Its exact gradient and Hessian in theta come from
:func:`aiauv_gym.model.actuation.actuation_index_kernel` (analytic derivatives of
B(theta), no look-up table); the rows need the Hessian only along the joint rates,
which :func:`~aiauv_gym.model.actuation.actuation_index_directional_kernel` gives
directly (same formula, contracted first), so

.. math:: \dot h = \nabla\sigma_b^T \dot\theta, \quad
    \ddot h = \nabla\sigma_b^T \ddot\theta + \dot\theta^T \nabla^2\sigma_b \dot\theta.
"""

from __future__ import annotations

import numpy as np

from aiauv_gym.control.barriers.base import Barrier, BarrierOutput
from aiauv_gym.control.context import ControlContext
from aiauv_gym.errors import ParameterError
from aiauv_gym.model import AIAUV
from aiauv_gym.model.actuation import actuation_index_directional_kernel, gram_determinant


class ActuationIndexBarrier(Barrier):
    """h = det(B(theta) B(theta)^T) - sigma_min >= 0.

    Args:
        model: The vehicle model (its packed parameters are used by the kernel).
        sigma_min: Smallest allowed actuation index (thesis: 0.1).
    """

    def __init__(
        self,
        model: AIAUV,
        sigma_min: float = 0.1,
        name: str = "actuation_index",
        gains: tuple[float, float] = (3.0, 4.0),
        slack_weight: float | None = None,
        tightening: float = 0.0,
    ):
        super().__init__([name], gains, slack_weight, tightening)
        if not (sigma_min >= 0 and np.isfinite(sigma_min)):
            raise ParameterError(f"sigma_min must be >= 0, got {sigma_min}")
        self.sigma_min = float(sigma_min)
        self.packed_params = model.packed_params

    def values(self, ctx: ControlContext) -> np.ndarray:
        """H = det(B B^T) - sigma_min from the context's B alone (no derivatives)."""
        return np.array([gram_determinant(ctx.terms.B) - self.sigma_min])

    def output(self, ctx: ControlContext) -> BarrierOutput:
        """Values and derivative structure."""
        rate = np.ascontiguousarray(ctx.zeta[6:])
        # Only theta_dot^T Hess theta_dot enters the row: the directional kernel gives it
        # without the full Hessian (same value, about 2x cheaper).
        sigma, grad, curvature = actuation_index_directional_kernel(
            self.packed_params, ctx.theta, rate
        )
        jac = np.zeros((1, ctx.n_dof))
        jac[0, 6:] = grad
        return BarrierOutput(
            np.array([sigma - self.sigma_min]),
            np.array([grad @ rate]),
            jac,
            np.array([curvature]),
        )
