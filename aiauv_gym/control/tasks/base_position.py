"""Base position task, thesis (5.52)-(5.56)."""

from __future__ import annotations

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import PositionTask, TaskOutput
from aiauv_gym.model.rotations import cross3


class BasePositionTask(PositionTask):
    r"""y = p_b - p_b,d in the world frame [m], relative degree 2.

    .. math:: \dot y = R_b v_b - \dot p_d, \quad
        \ddot y = [R_b\;0]\dot\zeta + R_b(\omega_b \times v_b) - \ddot p_d
    """

    def __init__(
        self,
        epsilon: float = 1.2,
        weight: float = 10.0,
        name: str = "base_position",
        normalization: str = "sqrt",
    ):
        super().__init__(name, epsilon, weight, normalization)

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and second-derivative structure."""
        r_b = ctx.base_rotation
        v_b, w_b = ctx.zeta[:3], ctx.zeta[3:6]
        jac = np.zeros((3, ctx.n_dof))
        jac[:, :3] = r_b
        drift = r_b @ cross3(w_b, v_b) - self.a_d
        return TaskOutput(ctx.x[:3] - self.p_d, r_b @ v_b - self.v_d, jac, drift)
