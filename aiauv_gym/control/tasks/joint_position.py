"""Joint-posture task: what the thesis leaves implicit about the redundant self-motion."""

from __future__ import annotations

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import EqualityTask, TaskOutput


class JointPostureTask(EqualityTask):
    r"""y = theta - theta_d [rad], relative degree 2: a preferred joint configuration.

    .. math:: \dot y = \dot\theta, \quad \ddot y = \ddot\theta = [0\;I]\dot\zeta.

    The thesis's tasks leave part of the vehicle's redundancy free: level 2 damps the
    joint rates and holds the base, but nothing holds the joint angles, so the
    self-motion is only neutrally stable and small differences in the start move the
    joints by up to 1.5 rad later in the scenario (docs/controller.md, choice 7).
    A weak posture task at the lowest priority gives that motion a restoring term.

    Args:
        n_joints: Number of joints n.
        epsilon: RES-CLF rate parameter (large: slow).
        weight: Slack penalty (small: the lowest priority in its level).
        name: Label.
        normalization: CLF-row normalisation (default the literal row).
    """

    def __init__(
        self,
        n_joints: int,
        epsilon: float = 2.0,
        weight: float = 1.0,
        name: str = "joint_posture",
        normalization: str = "none",
    ):
        super().__init__(name, int(n_joints), 2, epsilon, weight, normalization)
        self.theta_d = np.zeros(self.dim)

    def set_reference(self, theta: object) -> None:
        """Preferred joint angles theta_d [rad]. Shape (n,)."""
        self.theta_d = as_vector(theta, self.dim, "theta")

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Y = theta - theta_d, y_dot = theta_dot, y_ddot = theta_ddot."""
        jac = np.zeros((self.dim, ctx.n_dof))
        jac[:, 6:] = np.eye(self.dim)
        return TaskOutput(ctx.theta - self.theta_d, ctx.zeta[6:], jac, np.zeros(self.dim))
