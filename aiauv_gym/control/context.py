r"""Per-step quantities shared by every task and barrier.

A controller step evaluates the model once (:meth:`AIAUV.terms`) and the
end-effector kinematics once, packs them into a :class:`ControlContext`, and hands
that to every equality task and barrier. Each of them then only adds its own small
algebra, so kinematics and dynamics are never computed twice in a step.

The input enters through the generalised acceleration only,

.. math:: \dot\zeta = a_0(x) + B_\zeta(x) u, \quad a_0 = -M^{-1}(C\zeta + D\zeta + g),
    \; B_\zeta = M^{-1} B,

so a task whose r-th derivative is ``y^(r) = J_y zeta_dot + d`` has the
input-output terms ``A = J_y B_zeta`` and ``b = J_y a_0 + d`` (thesis (3.55)).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from aiauv_gym.model import AIAUV, DynamicsTerms, packed, vecops
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import kinematics as kin


class ControlContext(NamedTuple):
    """Quantities at one state, all in SI units.

    Attributes:
        x: State. Shape (13+2n,).
        t: Time [s].
        theta: Joint angles [rad]. Shape (n,).
        zeta: Generalised velocity (v_b, omega_b, theta_dot), base frame. Shape (6+n,).
        base_rotation: R_b, base to world. Shape (3, 3).
        terms: The model's :class:`~aiauv_gym.model.DynamicsTerms`.
        ee_position: End-effector position, world frame [m]. Shape (3,).
        ee_rotation: R_e, end-effector to world. Shape (3, 3).
        ee_jacobian: Body Jacobian J_e, rows (v, omega) in the EE frame. Shape (6, 6+n).
        ee_twist: J_e zeta, EE body twist. Shape (6,).
        ee_bias_acc: dJ_e/dt zeta. Shape (6,).
    """

    x: np.ndarray
    t: float
    theta: np.ndarray
    zeta: np.ndarray
    base_rotation: np.ndarray
    terms: DynamicsTerms
    ee_position: np.ndarray
    ee_rotation: np.ndarray
    ee_jacobian: np.ndarray
    ee_twist: np.ndarray
    ee_bias_acc: np.ndarray

    @property
    def n_dof(self) -> int:
        """6 + n."""
        return self.zeta.shape[0]

    def input_output(self, jac: np.ndarray, drift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` of ``y^(r) = b + A u`` given ``y^(r) = jac zeta_dot + drift``."""
        return jac @ self.terms.zeta_input, jac @ self.terms.zeta_drift + drift


def _ee_from_head(vec: np.ndarray, offset: float) -> np.ndarray:
    """Ad^-1(A_e) for A_e a translation by ``offset`` along x; rows (v, omega)."""
    out = vec.copy()
    out[1] += offset * vec[5]
    out[2] -= offset * vec[4]
    return out


@njit(cache=True, nogil=True)
def _shift_to_ee(vec, offset):  # pragma: no cover - compiled
    """:func:`_ee_from_head` (same arithmetic), compiled."""
    out = vec.copy()
    out[1] += offset * vec[5]
    out[2] -= offset * vec[4]
    return out


@njit(cache=True, nogil=True)
def _context_kernel(x, pk, offset):  # pragma: no cover - compiled
    """Everything :func:`build_context` computes but ``J_e zeta``, in one compiled call.

    The arithmetic of :meth:`AIAUV.terms` (:func:`~aiauv_gym.model.dynamics.control_terms`),
    :meth:`AIAUV.link_twists` and :func:`_ee_from_head`, so the context is the same
    bit for bit (``tests/test_control_derivatives.py``).
    """
    m, bias, b, drift, gain, jac, poses = dyn.control_terms(x, pk)
    n = pk[packed.AXES].shape[0]
    rots = kin.joint_rotations(pk[packed.AXES], x[7 : 7 + n].copy())
    _, acc = kin.link_twists(pk[packed.LENGTHS], pk[packed.AXES], rots, x[7 + n :].copy())
    head = poses[n]
    ee_position = head[:3, 3] + offset * head[:3, 0]
    return (
        m,
        bias,
        b,
        drift,
        gain,
        jac,
        poses,
        poses[0, :3, :3].copy(),
        ee_position,
        head[:3, :3].copy(),
        _shift_to_ee(jac[n], offset),
        _shift_to_ee(acc[n], offset),
    )


def build_context(model: AIAUV, x: np.ndarray, t: float = 0.0) -> ControlContext:
    """Evaluate the model and the end-effector kinematics once at state ``x``."""
    x = model.check_state(x)
    *terms, base_rot, ee_pos, ee_rot, jac_e, ee_bias = _context_kernel(
        x, model.packed_params, model.ee_offset
    )
    nc = model.n_config
    zeta = x[nc:]
    return ControlContext(
        x=x,
        t=float(t),
        theta=x[7:nc],
        zeta=zeta,
        base_rotation=base_rot,
        terms=DynamicsTerms(*terms),
        ee_position=ee_pos,
        ee_rotation=ee_rot,
        ee_jacobian=jac_e,
        # fixed-order sums (not BLAS), as the batched projection of VectorSafetyFilter
        ee_twist=vecops.matvec(jac_e, zeta),
        ee_bias_acc=ee_bias,
    )
