"""Quaternion and rotation helpers (unit quaternions q = (eta, eps), scalar first)."""

from __future__ import annotations

import numpy as np

from aiauv_gym.model.kinematics import quat_to_rot


def skew(v: np.ndarray) -> np.ndarray:
    """S(v) with S(v) w = v x w. Shape (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b. Shape (4,)."""
    eta = a[0] * b[0] - a[1:] @ b[1:]
    eps = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.concatenate([[eta], eps])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q* = (eta, -eps)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (eta >= 0) of a rotation matrix, Shepperd's method."""
    tr = np.trace(r)
    cand = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
    k = int(np.argmax(cand))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m])
        q = np.empty(4)
        q[0] = (r[m, j] - r[j, m]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + m] = (r[m, i] + r[i, m]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_from_axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` [rad] about the unit ``axis``."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2.0)], np.sin(angle / 2.0) * axis])


__all__ = [
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_multiply",
    "quat_to_rot",
    "rot_to_quat",
    "skew",
]
