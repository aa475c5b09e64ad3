r"""Base attitude task: the end-effector attitude task's quaternion error on the base.

y = vector part of q_d (x) q_b* with q_b the base attitude; the base's body twist is
zeta[0:6], its body Jacobian the constant ``[I_6, 0]`` (so dJ_b/dt zeta = 0), and the
derivatives are those of :mod:`aiauv_gym.control.tasks.ee_attitude` with these
quantities. Not a task of the thesis: a lower-priority hold of the base's attitude,
which the thesis's tasks leave free (in the end-effector task's null space a current
turns the base, docs/ocean.md).
"""

from __future__ import annotations

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import TaskOutput
from aiauv_gym.control.tasks.ee_attitude import EndEffectorAttitudeTask, _attitude_terms


class BaseAttitudeTask(EndEffectorAttitudeTask):
    """y = vector part of q_d (x) q_b*, relative degree 2 (dimensionless).

    Args:
        epsilon: RES-CLF rate parameter; smaller is faster.
        weight: Slack penalty of the CLF row.
        name: Label used in results.
        normalization: CLF-row normalisation (see :class:`EqualityTask`).
    """

    def __init__(
        self,
        epsilon: float = 1.2,
        weight: float = 10.0,
        name: str = "base_attitude",
        normalization: str = "sqrt",
    ):
        super().__init__(epsilon, weight, name, normalization)
        self._jac: np.ndarray | None = None

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and second-derivative structure of the base attitude."""
        n_dof = ctx.n_dof
        if self._jac is None or self._jac.shape[1] != n_dof:
            self._jac = np.eye(6, n_dof)
        eps, eps_dot, jac, drift = _attitude_terms(
            self.q_d,
            np.ascontiguousarray(ctx.base_rotation),
            np.ascontiguousarray(ctx.zeta[:6]),
            self._jac,
            np.zeros(6),
            self.omega_d,
            self.omega_dot_d,
        )
        return TaskOutput(eps, eps_dot, jac, drift)
