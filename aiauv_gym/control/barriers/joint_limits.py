"""Joint limit avoidance, thesis (5.20)-(5.27): two barriers per joint."""

from __future__ import annotations

from functools import cached_property

import numpy as np

from aiauv_gym._validation import as_array
from aiauv_gym.control.barriers.base import Barrier, BarrierOutput
from aiauv_gym.control.context import ControlContext
from aiauv_gym.errors import ParameterError


class JointLimitBarriers(Barrier):
    """h = theta_i - theta_min,i and h = theta_max,i - theta_i for every joint [rad].

    Rows are ordered (lower_0, ..., lower_{n-1}, upper_0, ..., upper_{n-1}) as in
    (5.26)-(5.27); ``h_ddot = +-theta_ddot_i``.

    Args:
        limits: Lower and upper limit per joint [rad]. Shape (n, 2).
    """

    def __init__(
        self,
        limits: object,
        gains: tuple[float, float] = (3.0, 4.0),
        slack_weight: float | None = None,
        tightening: float = 0.0,
    ):
        lim = np.asarray(limits, dtype=float)
        lim = as_array(lim, (lim.shape[0], 2) if lim.ndim == 2 else (-1, 2), "joint limits")
        if np.any(lim[:, 0] >= lim[:, 1]):
            raise ParameterError(f"joint limits need lower < upper, got {lim}")
        n = lim.shape[0]
        names = [f"joint{i + 1}_lower" for i in range(n)] + [
            f"joint{i + 1}_upper" for i in range(n)
        ]
        super().__init__(names, gains, slack_weight, tightening)
        self.limits = lim
        self.n_joints = n

    def output(self, ctx: ControlContext) -> BarrierOutput:
        """Values and derivative structure."""
        theta, rate = ctx.theta, ctx.zeta[6:]
        h = np.concatenate([theta - self.limits[:, 0], self.limits[:, 1] - theta])
        return BarrierOutput(h, np.concatenate([rate, -rate]), self._jacobian, self._zeros)

    @cached_property
    def _jacobian(self) -> np.ndarray:
        """The constant J_h = (+-e_{6+i}) rows, read-only. Shape (2n, 6+n)."""
        n = self.n_joints
        jac = np.zeros((2 * n, 6 + n))
        idx = np.arange(n)
        jac[idx, 6 + idx] = 1.0
        jac[n + idx, 6 + idx] = -1.0
        jac.setflags(write=False)
        return jac

    @cached_property
    def _zeros(self) -> np.ndarray:
        out = np.zeros(2 * self.n_joints)
        out.setflags(write=False)
        return out
