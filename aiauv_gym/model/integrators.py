"""Fixed-step integrators for the AIAUV state (numba-compiled).

Two explicit schemes, both with a zero-order hold on the input over the step:

* ``"rk4"`` — classical 4th-order Runge-Kutta (the default);
* ``"bs3"`` — Bogacki-Shampine 3rd order, MATLAB/Simulink's fixed-step ``ode3``
  used by the thesis:
  k1 = f(x), k2 = f(x + h k1/2), k3 = f(x + 3h k2/4),
  x+ = x + h (2 k1 + 3 k2 + 4 k3)/9.

The base quaternion (entries 3:7 of the state) is renormalised after every
substep, so ``||q|| = 1`` holds to machine precision along a rollout.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aiauv_gym.model.dynamics import state_derivative

_JIT = {"cache": True, "nogil": True}

INTEGRATORS = ("rk4", "bs3")


@njit(**_JIT)
def _renormalise(x: np.ndarray) -> None:
    norm = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    x[3:7] /= norm


@njit(**_JIT)
def rk4_step(x: np.ndarray, u: np.ndarray, h: float, pk: tuple) -> np.ndarray:
    """One classical RK4 step of length h [s]."""
    k1 = state_derivative(x, u, pk)
    k2 = state_derivative(x + 0.5 * h * k1, u, pk)
    k3 = state_derivative(x + 0.5 * h * k2, u, pk)
    k4 = state_derivative(x + h * k3, u, pk)
    out = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    _renormalise(out)
    return out


@njit(**_JIT)
def bs3_step(x: np.ndarray, u: np.ndarray, h: float, pk: tuple) -> np.ndarray:
    """One Bogacki-Shampine (ode3) step of length h [s]."""
    k1 = state_derivative(x, u, pk)
    k2 = state_derivative(x + 0.5 * h * k1, u, pk)
    k3 = state_derivative(x + 0.75 * h * k2, u, pk)
    out = x + (h / 9.0) * (2.0 * k1 + 3.0 * k2 + 4.0 * k3)
    _renormalise(out)
    return out


@njit(**_JIT)
def integrate(
    x: np.ndarray, u: np.ndarray, dt: float, n_sub: int, method: int, pk: tuple
) -> np.ndarray:
    """Advance x by dt [s] in ``n_sub`` equal substeps; method 0 = RK4, 1 = BS3."""
    h = dt / n_sub
    out = x.copy()
    for _ in range(n_sub):
        if method == 0:
            out = rk4_step(out, u, h, pk)
        else:
            out = bs3_step(out, u, h, pk)
    return out
