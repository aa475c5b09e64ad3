"""Base position task, thesis (5.52)-(5.56)."""

from __future__ import annotations

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import EqualityTask, TaskOutput


class BasePositionTask(EqualityTask):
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
        super().__init__(name, 3, 2, epsilon, weight, normalization)
        self.set_reference(np.zeros(3))

    def set_reference(self, position: object, velocity: object = None, acceleration: object = None):
        """Desired base position [m], velocity [m/s], acceleration [m/s^2], world frame."""
        self.p_d = as_vector(position, 3, "position")
        self.v_d = np.zeros(3) if velocity is None else as_vector(velocity, 3, "velocity")
        self.a_d = (
            np.zeros(3) if acceleration is None else as_vector(acceleration, 3, "acceleration")
        )

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and second-derivative structure."""
        r_b = ctx.base_rotation
        v_b, w_b = ctx.zeta[:3], ctx.zeta[3:6]
        jac = np.zeros((3, ctx.n_dof))
        jac[:, :3] = r_b
        drift = r_b @ np.cross(w_b, v_b) - self.a_d
        return TaskOutput(ctx.x[:3] - self.p_d, r_b @ v_b - self.v_d, jac, drift)
