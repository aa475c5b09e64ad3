"""End-effector position task, thesis (5.33)-(5.38)."""

from __future__ import annotations

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import PositionTask, TaskOutput
from aiauv_gym.model.rotations import cross3


class EndEffectorPositionTask(PositionTask):
    r"""y = p_e - p_d in the world frame [m], relative degree 2.

    .. math::
        \dot y = R_e v_e - \dot p_d, \quad
        \ddot y = [R_e\;0] (J_e \dot\zeta + \dot J_e \zeta) + R_e(\omega_e \times v_e)
        - \ddot p_d

    (5.35)-(5.38), with (v_e, omega_e) = J_e zeta the end-effector body twist.
    """

    def __init__(
        self,
        epsilon: float = 1.2,
        weight: float = 60.0,
        name: str = "ee_position",
        normalization: str = "sqrt",
    ):
        super().__init__(name, epsilon, weight, normalization)

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and second-derivative structure."""
        r_e = ctx.ee_rotation
        v_e, w_e = ctx.ee_twist[:3], ctx.ee_twist[3:]
        jac = r_e @ ctx.ee_jacobian[:3]
        drift = r_e @ (ctx.ee_bias_acc[:3] + cross3(w_e, v_e)) - self.a_d
        return TaskOutput(ctx.ee_position - self.p_d, r_e @ v_e - self.v_d, jac, drift)
