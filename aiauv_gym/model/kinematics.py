r"""Kinematics kernels of the AIAUV, thesis Section 4.2 (numba-compiled).

Conventions (VEHICLE.md): world frame North-West-Up; base pose (p, q) with a unit
quaternion q = (eta, eps), scalar first; link frame i at the joint at the link's
back end; ``A_i(theta_i) = Trans(l_i e_x) Rot(lambda_i, theta_i)`` (4.25)-(4.26).
Twists are ordered (v, omega) and expressed in the frame they belong to (body
twists). Indices are 0-based: link 0 is the base (tail), joint i joins link i to
link i + 1.

The recursions:

.. math::
    J_0 = [I_6\;0], \quad J_{i+1} = \mathrm{Ad}^{-1}(A_i) J_i + [0 \cdots a_i \cdots 0]
    \quad (4.41)-(4.43)

    \dot J_{i+1} = -\dot\theta_i\,\mathrm{ad}(a_i) J_{i+1} + \mathrm{Ad}^{-1}(A_i)\dot J_i
    \quad (4.44)-(4.45)

with the joint twist a_i = (0, lambda_i) (4.24). These functions take and return
plain arrays so numba can compile them; :class:`aiauv_gym.model.AIAUV` wraps them
with validation and documentation.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_JIT = {"cache": True, "fastmath": False, "nogil": True}
_INLINE = {"inline": "always", **_JIT}  # small helpers of hot loops: no call overhead


@njit(**_JIT)
def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R(q) = I + 2 eta S(eps) + 2 S(eps)^2 (4.9) of a unit quaternion."""
    r = np.empty((3, 3))
    quat_to_rot_into(q, r)
    return r


@njit(**_INLINE)
def quat_to_rot_into(q: np.ndarray, r: np.ndarray) -> None:
    """:func:`quat_to_rot` written into ``r[:3, :3]`` (no allocation)."""
    eta, e1, e2, e3 = q[0], q[1], q[2], q[3]
    r[0, 0] = 1.0 - 2.0 * (e2 * e2 + e3 * e3)
    r[0, 1] = 2.0 * (e1 * e2 - eta * e3)
    r[0, 2] = 2.0 * (e1 * e3 + eta * e2)
    r[1, 0] = 2.0 * (e1 * e2 + eta * e3)
    r[1, 1] = 1.0 - 2.0 * (e1 * e1 + e3 * e3)
    r[1, 2] = 2.0 * (e2 * e3 - eta * e1)
    r[2, 0] = 2.0 * (e1 * e3 - eta * e2)
    r[2, 1] = 2.0 * (e2 * e3 + eta * e1)
    r[2, 2] = 1.0 - 2.0 * (e1 * e1 + e2 * e2)


@njit(**_JIT)
def quat_rate_matrix(q: np.ndarray) -> np.ndarray:
    """T_q(q) of (4.10): q_dot = T_q(q) omega, omega in the body frame. Shape (4, 3)."""
    eta, e1, e2, e3 = q[0], q[1], q[2], q[3]
    t = np.empty((4, 3))
    t[0, 0], t[0, 1], t[0, 2] = -e1, -e2, -e3
    t[1, 0], t[1, 1], t[1, 2] = eta, -e3, e2
    t[2, 0], t[2, 1], t[2, 2] = e3, eta, -e1
    t[3, 0], t[3, 1], t[3, 2] = -e2, e1, eta
    return 0.5 * t


@njit(**_JIT)
def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula exp(S(lambda) theta) (4.23) for a unit axis."""
    r = np.empty((3, 3))
    axis_rotation_into(axis, angle, r)
    return r


@njit(**_INLINE)
def axis_rotation_into(axis: np.ndarray, angle: float, r: np.ndarray) -> None:
    """:func:`axis_rotation` written into ``r`` (no allocation)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    v = 1.0 - c
    r[0, 0] = c + x * x * v
    r[0, 1] = x * y * v - z * s
    r[0, 2] = x * z * v + y * s
    r[1, 0] = y * x * v + z * s
    r[1, 1] = c + y * y * v
    r[1, 2] = y * z * v - x * s
    r[2, 0] = z * x * v - y * s
    r[2, 1] = z * y * v + x * s
    r[2, 2] = c + z * z * v


@njit(**_JIT)
def joint_rotations(axes: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Rotation part of every A_i(theta_i). Shape (n, 3, 3)."""
    out = np.empty((theta.shape[0], 3, 3))
    joint_rotations_into(axes, theta, out)
    return out


@njit(**_JIT)
def joint_rotations_into(axes: np.ndarray, theta: np.ndarray, out: np.ndarray) -> None:
    """:func:`joint_rotations` written into ``out`` (n, 3, 3) (no allocation)."""
    for i in range(theta.shape[0]):
        axis_rotation_into(axes[i], theta[i], out[i])


@njit(**_INLINE)
def _adinv_apply(rot: np.ndarray, length: float, src: np.ndarray, dst: np.ndarray, ncol: int):
    """dst[:, :ncol] = Ad^{-1}(A) src[:, :ncol] for A = (rot, length e_x) (4.38)."""
    for k in range(ncol):
        vx, vy, vz = src[0, k], src[1, k], src[2, k]
        wx, wy, wz = src[3, k], src[4, k], src[5, k]
        # v - p x w with p = (length, 0, 0): p x w = (0, -length wz, length wy)
        ux, uy, uz = vx, vy + length * wz, vz - length * wy
        for r in range(3):
            dst[r, k] = rot[0, r] * ux + rot[1, r] * uy + rot[2, r] * uz
            dst[3 + r, k] = rot[0, r] * wx + rot[1, r] * wy + rot[2, r] * wz


@njit(**_JIT)
def link_jacobians(lengths: np.ndarray, axes: np.ndarray, rots: np.ndarray) -> np.ndarray:
    """Body Jacobians J_i of every link, (4.41)-(4.43). Shape (L, 6, 6 + n).

    Columns beyond 6 + i of J_i are zero (joints distal to link i).
    """
    n = axes.shape[0]
    nd = 6 + n
    jac = np.zeros((n + 1, 6, nd))
    for r in range(6):
        jac[0, r, r] = 1.0
    link_jacobians_into(lengths, axes, rots, jac)
    return jac


@njit(**_JIT)
def link_jacobians_into(
    lengths: np.ndarray, axes: np.ndarray, rots: np.ndarray, jac: np.ndarray
) -> None:
    """:func:`link_jacobians` into ``jac``, which must hold J_0 = [I 0] and zeros elsewhere.

    Writes only the entries that depend on the joint angles (columns < 6 + i of J_i and
    the joint column's angular rows), so a zeroed workspace can be reused.
    """
    n = axes.shape[0]
    for i in range(n):
        _adinv_apply(rots[i], lengths[i], jac[i], jac[i + 1], 6 + i)
        jac[i + 1, 3, 6 + i] = axes[i, 0]
        jac[i + 1, 4, 6 + i] = axes[i, 1]
        jac[i + 1, 5, 6 + i] = axes[i, 2]


@njit(**_INLINE)
def _ad_joint_apply(axis: np.ndarray, scale: float, src: np.ndarray, dst: np.ndarray, ncol: int):
    """dst[:, :ncol] -= scale * ad(a) src[:, :ncol] with a = (0, axis): ad(a) = diag(S, S)."""
    ax, ay, az = axis[0], axis[1], axis[2]
    for k in range(ncol):
        for b in (0, 3):
            x, y, z = src[b, k], src[b + 1, k], src[b + 2, k]
            dst[b, k] -= scale * (ay * z - az * y)
            dst[b + 1, k] -= scale * (az * x - ax * z)
            dst[b + 2, k] -= scale * (ax * y - ay * x)


@njit(**_JIT)
def link_jacobian_derivatives(
    lengths: np.ndarray, axes: np.ndarray, rots: np.ndarray, jac: np.ndarray, theta_dot: np.ndarray
) -> np.ndarray:
    """Time derivatives dJ_i/dt of the body Jacobians, (4.44)-(4.45). Shape (L, 6, 6 + n)."""
    n = axes.shape[0]
    djac = np.zeros_like(jac)
    for i in range(n):
        _adinv_apply(rots[i], lengths[i], djac[i], djac[i + 1], 6 + i)
        _ad_joint_apply(axes[i], theta_dot[i], jac[i + 1], djac[i + 1], 7 + i)
    return djac


@njit(**_INLINE)
def _twist_adinv(rot: np.ndarray, length: float, vin: np.ndarray, vout: np.ndarray):
    ux, uy, uz = vin[0], vin[1] + length * vin[5], vin[2] - length * vin[4]
    for r in range(3):
        vout[r] = rot[0, r] * ux + rot[1, r] * uy + rot[2, r] * uz
        vout[3 + r] = rot[0, r] * vin[3] + rot[1, r] * vin[4] + rot[2, r] * vin[5]


@njit(**_JIT)
def link_twists(
    lengths: np.ndarray, axes: np.ndarray, rots: np.ndarray, zeta: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Body twists V_i = J_i zeta and velocity-product accelerations c_i = dJ_i/dt zeta.

    Computed by the same recursions as the Jacobians without forming them.
    Returns (V, c), each of shape (L, 6).
    """
    n = axes.shape[0]
    twist = np.zeros((n + 1, 6))
    acc = np.zeros((n + 1, 6))
    link_twists_into(lengths, axes, rots, zeta, twist, acc)
    return twist, acc


@njit(**_JIT)
def link_twists_into(
    lengths: np.ndarray,
    axes: np.ndarray,
    rots: np.ndarray,
    zeta: np.ndarray,
    twist: np.ndarray,
    acc: np.ndarray,
) -> None:
    """:func:`link_twists` written into ``twist`` and ``acc`` (L, 6) (no allocation)."""
    n = axes.shape[0]
    for r in range(6):
        twist[0, r] = zeta[r]
        acc[0, r] = 0.0
    for i in range(n):
        _twist_adinv(rots[i], lengths[i], twist[i], twist[i + 1])
        rate = zeta[6 + i]
        twist[i + 1, 3] += axes[i, 0] * rate
        twist[i + 1, 4] += axes[i, 1] * rate
        twist[i + 1, 5] += axes[i, 2] * rate
        _twist_adinv(rots[i], lengths[i], acc[i], acc[i + 1])
        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
        for b in (0, 3):
            x, y, z = twist[i + 1, b], twist[i + 1, b + 1], twist[i + 1, b + 2]
            acc[i + 1, b] -= rate * (ay * z - az * y)
            acc[i + 1, b + 1] -= rate * (az * x - ax * z)
            acc[i + 1, b + 2] -= rate * (ax * y - ay * x)


@njit(**_JIT)
def link_poses(
    lengths: np.ndarray, rots: np.ndarray, position: np.ndarray, quat: np.ndarray
) -> np.ndarray:
    """World poses H_i of every link frame (4.14)-(4.16). Shape (L, 4, 4)."""
    n = rots.shape[0]
    poses = np.zeros((n + 1, 4, 4))
    for i in range(n + 1):
        poses[i, 3, 3] = 1.0
    link_poses_into(lengths, rots, position, quat, poses)
    return poses


@njit(**_JIT)
def link_poses_into(
    lengths: np.ndarray, rots: np.ndarray, position: np.ndarray, quat: np.ndarray, poses: np.ndarray
) -> None:
    """:func:`link_poses` into ``poses`` (L, 4, 4), whose last rows must be (0, 0, 0, 1)."""
    n = rots.shape[0]
    quat_to_rot_into(quat, poses[0])
    for r in range(3):
        poses[0, r, 3] = position[r]
    for i in range(n):
        for r in range(3):
            poses[i + 1, r, 3] = poses[i, r, 3] + lengths[i] * poses[i, r, 0]
        _matmul3(poses[i], rots[i], poses[i + 1])


@njit(**_INLINE)
def _matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out[:3, :3] = a[:3, :3] @ b[:3, :3] without numba's BLAS call (slow at 3 x 3)."""
    for r in range(3):
        for c in range(3):
            out[r, c] = a[r, 0] * b[0, c] + a[r, 1] * b[1, c] + a[r, 2] * b[2, c]


@njit(**_JIT)
def relative_rotations(rots: np.ndarray) -> np.ndarray:
    """Rotation of every link frame relative to the base frame, R_{1,i}. Shape (L, 3, 3)."""
    out = np.empty((rots.shape[0] + 1, 3, 3))
    relative_rotations_into(rots, out)
    return out


@njit(**_JIT)
def relative_rotations_into(rots: np.ndarray, out: np.ndarray) -> None:
    """:func:`relative_rotations` written into ``out`` (L, 3, 3) (no allocation)."""
    for r in range(3):
        for c in range(3):
            out[0, r, c] = 1.0 if r == c else 0.0
    for i in range(rots.shape[0]):
        _matmul3(out[i], rots[i], out[i + 1])
