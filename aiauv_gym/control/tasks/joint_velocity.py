"""Joint-velocity regulation task, thesis (5.58)-(5.60)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import EqualityTask, TaskOutput
from aiauv_gym.errors import ConfigurationError


class JointVelocityTask(EqualityTask):
    """y = theta_dot of the selected joints [rad/s], relative degree 1.

    The thesis regulates the first n - 1 joints (the last is fixed by the
    end-effector attitude): ``joints=range(n - 1)``.

    Args:
        n_joints: Number of joints n of the vehicle.
        joints: 0-based indices of the regulated joints; default the first n - 1.
    """

    def __init__(
        self,
        n_joints: int,
        joints: Sequence[int] | None = None,
        epsilon: float = 0.5,
        weight: float = 10.0,
        name: str = "joint_velocity",
        normalization: str = "sqrt",
    ):
        idx = np.arange(n_joints - 1) if joints is None else np.asarray(joints, dtype=int)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= n_joints):
            raise ConfigurationError(f"joints must index 0..{n_joints - 1}, got {idx}")
        super().__init__(name, int(idx.size), 1, epsilon, weight, normalization)
        self.joints = idx
        self.n_joints = n_joints

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Y = J_4 zeta and y_dot = J_4 zeta_dot."""
        jac = np.zeros((self.dim, ctx.n_dof))
        jac[np.arange(self.dim), 6 + self.joints] = 1.0
        return TaskOutput(ctx.zeta[6 + self.joints], None, jac, np.zeros(self.dim))
