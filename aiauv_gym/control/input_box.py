r"""The input and rate box of an AIAUV env, and its compiled twin.

.. math::
    \max(-u_{\max}, u_{k-1} - \Delta u_{\max}) \le u_k
    \le \min(u_{\max}, u_{k-1} + \Delta u_{\max})

:class:`InputBox` is the one place where the box is computed in Python (the env's
:meth:`~aiauv_gym.envs.base.AIAUVBaseEnv.input_box`, the QP hierarchy's
:meth:`~aiauv_gym.control.hierarchy.HierarchicalQP.box`, the action interfaces and
the safety filter all use it); :func:`box_interval` is its compiled twin for the
certificate's kernels (same operations, same bits).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class InputBox(NamedTuple):
    """The input and rate box of one env: ``|u| <= u_max`` and ``|u - u_prev| <= du_max``.

    Attributes:
        u_max: Input limit [N, N m] (every thruster force and joint torque).
        du_max: Largest input change per control period [N, N m]; ``inf`` for none.
    """

    u_max: float
    du_max: float

    def bounds(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` of the box around ``u_prev`` [N, N m]. Shapes as ``u_prev``.

        ``u_max`` and ``du_max`` may also be arrays of shape (m,) (per-input limits).
        """
        u_max, du = self.u_max, self.du_max
        lo = np.minimum(np.maximum(u_prev - du, -u_max), u_max)
        return lo, np.minimum(np.maximum(u_prev + du, -u_max), u_max)

    def clip(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """``u`` clipped into the box around ``u_prev`` [N, N m]."""
        lo, hi = self.bounds(u_prev)
        return np.minimum(np.maximum(u, lo), hi)


@njit(cache=True, nogil=True, inline="always")
def box_interval(u_prev: float, du_max: float, u_max: float) -> tuple[float, float]:
    """Compiled twin of :meth:`InputBox.bounds` for one input: ``(lo, hi)`` [N, N m].

    The same operations in the same order, so the same bits wherever ``|u_prev| <=
    u_max`` (every input the env applies).
    """
    lo = min(max(u_prev - du_max, -u_max), u_max)
    hi = min(max(u_prev + du_max, -u_max), u_max)
    return lo, hi


__all__ = ["InputBox", "box_interval"]
