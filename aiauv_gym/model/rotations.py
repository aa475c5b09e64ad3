"""Quaternion and rotation helpers (unit quaternions q = (eta, eps), scalar first).

numba-compiled: they run on the controller's hot path, where numpy's per-call
overhead on 3- and 4-vectors (``np.cross`` alone costs about 10 us) would dominate.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aiauv_gym.model.kinematics import quat_to_rot

_JIT = {"cache": True, "nogil": True}


@njit(**_JIT)
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A x b for 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(**_JIT)
def skew(v: np.ndarray) -> np.ndarray:
    """S(v) with S(v) w = v x w. Shape (3, 3)."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(**_JIT)
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b. Shape (4,)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + b[0] * a[1] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] + b[0] * a[2] + a[3] * b[1] - a[1] * b[3]
    out[3] = a[0] * b[3] + b[0] * a[3] + a[1] * b[2] - a[2] * b[1]
    return out


@njit(**_JIT)
def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q* = (eta, -eps)."""
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = q[0], -q[1], -q[2], -q[3]
    return out


@njit(**_JIT)
def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (eta >= 0) of a rotation matrix, Shepperd's method."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    q = np.empty(4)
    k, best = 0, tr
    for i in range(3):
        if r[i, i] > best:
            k, best = i + 1, r[i, i]
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q[0] = 0.25 * s
        q[1] = (r[2, 1] - r[1, 2]) / s
        q[2] = (r[0, 2] - r[2, 0]) / s
        q[3] = (r[1, 0] - r[0, 1]) / s
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m])
        q[0] = (r[m, j] - r[j, m]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + m] = (r[m, i] + r[i, m]) / s
    q /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:
        q = -q
    return q


@njit(**_JIT)
def attitude_error_quaternion(q_d: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """q~ = q_d (x) q_e* of a desired quaternion and a rotation matrix, with eta~ >= 0.

    Its vector part is the attitude error of thesis (5.40)-(5.42); the sign makes it
    point toward the nearer of the two equivalent quaternions.
    """
    q_t = quat_multiply(q_d, quat_conjugate(rot_to_quat(rotation)))
    return q_t if q_t[0] >= 0 else -q_t


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` [rad] about the unit ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])


__all__ = [
    "attitude_error_quaternion",
    "cross3",
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_multiply",
    "quat_to_rot",
    "rot_to_quat",
    "skew",
]
