"""Dot products, norms and 3 x 3 products of short vectors, in one fixed order.

numpy's ``a @ b`` and ``np.linalg.norm`` call BLAS, and which BLAS kernel runs (and
whether it fuses multiply-adds) depends on the CPU: on an AVX-512 machine OpenBLAS's
dot product of a 3-vector differs in the last bit from the left-to-right sum an AVX2
machine gives. The single env's observation, barriers and reward terms use these
functions, and so do the compiled batch kernels of the native vector env
(:mod:`aiauv_gym.envs._vector_kernels`), so a batched vehicle is the single env bit
for bit on every machine. Sums run left to right, with no fused multiply-add (numba
compiles without ``fastmath``), and they are faster than numpy on vectors this short.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True}


@njit(**_JIT)
def dot(a: np.ndarray, b: np.ndarray) -> float:  # pragma: no cover - compiled
    """``sum_k a[k] * b[k]``, summed left to right (1-D arrays of one length)."""
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k] * b[k]
    return s


@njit(**_JIT)
def norm(a: np.ndarray) -> float:  # pragma: no cover - compiled
    """Euclidean norm ``sqrt(dot(a, a))`` of a 1-D array."""
    return math.sqrt(dot(a, a))


@njit(**_JIT)
def matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``a @ v`` for a 2-D ``a`` (k, n) and a 1-D ``v`` (n,), each row summed left to right.

    Entry r is ``dot(a[r], v)``. Shape (k,).
    """
    out = np.empty(a.shape[0])
    for r in range(a.shape[0]):
        s = 0.0
        for k in range(v.shape[0]):
            s += a[r, k] * v[k]
        out[r] = s
    return out


@njit(**_JIT)
def rt_times(rot: np.ndarray, v: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """``rot.T @ v`` for a 3 x 3 ``rot`` (a world -> body rotation of a world vector).

    Entry r is ``rot[0, r] * v[0] + rot[1, r] * v[1] + rot[2, r] * v[2]``. Shape (3,).
    """
    out = np.empty(3)
    for r in range(3):
        out[r] = rot[0, r] * v[0] + rot[1, r] * v[1] + rot[2, r] * v[2]
    return out
