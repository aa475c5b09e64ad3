r"""Conditioning of the task objective :math:`\|A u + b\|^2` (docs/controller.md, choice 1).

The thesis objective (5.79) stacks every equality task, :math:`y_i^{(r)} = b_i + A_i u`
with :math:`A_i = J_i M^{-1} B`. It sees the inputs only through the generalised
acceleration they cause, so :math:`H = A^\top A` is nearly singular: on the thesis
vehicle at the scenario's start it has one zero eigenvalue (the null space of the
14 x 15 actuator matrix B: a combination of thrusts and joint torques that cancels
out, an *internal force*) and six between 1e-5 and 3e-4 (thrust patterns that move
the heavy base a little), against 1e-2 to 12 for the rest. Left alone, the QP solution
drifts freely along those directions from step to step; as B(theta) turns, what was
stored there leaks into the generalised forces.

:func:`condition_objective` adds a positive semi-definite term :math:`R` to
:math:`H` (:data:`CONDITIONINGS`):

* ``"none"``: :math:`R = 0` (only the controller's absolute ``regularization``).
* ``"ridge"``: :math:`R = \kappa\,\lambda_{\max}(H)\, I` — a Tikhonov term relative to
  the objective's own scale, so the condition number of :math:`H + R` is at most
  about :math:`1/\kappa`; it also biases the directions the objective does see.
* ``"floor"`` (the ready-made controllers' default): raise every eigenvalue of
  :math:`H` below :math:`\kappa\,\lambda_{\max}(H)` to that floor,
  :math:`R = \sum_{\lambda_i < \kappa\lambda_{\max}} (\kappa\lambda_{\max} - \lambda_i)
  v_i v_i^\top`. Only the directions the objective barely sees are regularised (a
  minimum-effort choice there); the others keep the thesis's cost exactly. Same
  condition-number bound :math:`1/\kappa`.
* ``"internal_force"``: :math:`R = \lambda_{\max}(H)\, N N^\top`, with N an orthonormal
  basis of the null space of B(theta): the internal force costs as much as the most
  visible direction; the weakly seen thrust directions are left as they are.
* ``"jacobi"``: :math:`R = \kappa\,\mathrm{diag}(H)`, a ridge in inputs scaled by
  their own effect on the objective (thrust and torque have different effects).

All are scale-free: :math:`\kappa` is a relative number, not a weight in the
objective's units. The measurements that chose ``"floor"`` with :math:`\kappa = 10^{-4}`
are in ``docs/controller.md``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aiauv_gym.errors import ConfigurationError, ParameterError

CONDITIONINGS = ("none", "ridge", "floor", "internal_force", "jacobi")


def check_conditioning(mode: str, kappa: float) -> tuple[str, float]:
    """Validate a conditioning mode and its relative weight; return them.

    Raises:
        ConfigurationError: For an unknown mode.
        ParameterError: For a kappa that is not in (0, 1).
    """
    if mode not in CONDITIONINGS:
        raise ConfigurationError(f"conditioning must be one of {CONDITIONINGS}, got {mode!r}")
    kappa = float(kappa)
    if not 0.0 < kappa < 1.0:
        raise ParameterError(f"conditioning kappa must be in (0, 1), got {kappa}")
    return mode, kappa


def internal_force_basis(B: np.ndarray, rel_tol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis of the null space of ``B`` (shape (n, m)); shape (m, k), k >= 0.

    Columns beyond the rank n, and those with a singular value below
    ``rel_tol * s_max``, are returned.
    """
    _, s, vt = np.linalg.svd(B)
    rank = int(np.sum(s > rel_tol * (s[0] if s.size else 0.0)))
    return vt[rank:].T


def condition_objective(
    H: np.ndarray, mode: str, kappa: float, B: np.ndarray | None = None
) -> np.ndarray:
    r"""Return :math:`H + R` for the conditioning ``mode`` (see the module docstring).

    Args:
        H: :math:`A^\top A`, symmetric positive semi-definite. Shape (m, m).
        mode: One of :data:`CONDITIONINGS`.
        kappa: Relative weight (``"ridge"``, ``"floor"``, ``"jacobi"``).
        B: Actuator matrix, needed by ``"internal_force"``. Shape (n, m).

    Raises:
        ConfigurationError: If ``"internal_force"`` is asked for without ``B``.
    """
    if mode == "none":
        return H
    if mode == "jacobi":
        return H + np.diag(kappa * np.diag(H))
    if mode == "floor":
        return _floor_kernel(np.ascontiguousarray(H, dtype=np.float64), float(kappa))
    w, v = np.linalg.eigh(H)
    top = max(float(w[-1]), 0.0)
    if mode == "ridge":
        return H + (kappa * top) * np.eye(H.shape[0])
    if mode == "internal_force":
        if B is None:
            raise ConfigurationError("conditioning 'internal_force' needs the actuator matrix B")
        n = internal_force_basis(B)
        return H + top * (n @ n.T)
    raise ConfigurationError(f"conditioning must be one of {CONDITIONINGS}, got {mode!r}")


@njit(cache=True, nogil=True)
def _floor_kernel(H, kappa):  # pragma: no cover - compiled
    """``H`` with every eigenvalue below ``kappa * lambda_max`` raised to it (one eigh)."""
    w, v = np.linalg.eigh(H)
    floor = kappa * max(w[-1], 0.0)
    out = H.copy()
    m = H.shape[0]
    for k in range(m):
        if w[k] < floor:
            lift = floor - w[k]
            for i in range(m):
                vi = v[i, k] * lift
                for j in range(m):
                    out[i, j] += vi * v[j, k]
    return out
