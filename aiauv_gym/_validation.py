"""Input validation helpers used at the public boundary."""

from __future__ import annotations

import math

import numpy as np

from aiauv_gym.errors import InputShapeError, NonFiniteError


def as_vector(value: object, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``size``.

    Raises:
        InputShapeError: If the shape is not ``(size,)``.
        NonFiniteError: If any entry is NaN or infinite.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InputShapeError(f"{name} must have shape ({size},), got {arr.shape}")
    # Fast path: a NaN or inf entry makes the sum non-finite; only then (or when huge
    # finite entries overflow it) is the exact elementwise check run.
    if not math.isfinite(np.add.reduce(arr)) and not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} contains NaN or infinite entries: {arr}")
    return arr


def as_array(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of the given shape."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise InputShapeError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} contains NaN or infinite entries")
    return arr
