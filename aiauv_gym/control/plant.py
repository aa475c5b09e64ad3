"""The plant as a filter, a certificate or an action interface needs it, frozen.

:class:`PlantSpec` is what an AIAUV env exposes once
(:attr:`AIAUVBaseEnv.plant_spec <aiauv_gym.envs.base.AIAUVBaseEnv.plant_spec>`):
the control period, how the env integrates it (substeps, scheme), the model
parameters packed for the compiled kernels (named entries:
:mod:`aiauv_gym.model.packed`), the input and rate box, the actuation bound, the joint
limits and the end-effector offset. Consumers read it instead of the model's or the
env's private members.

It describes the *nominal* model (``env.model``), the one the certificate predicts
with; the simulated plant (``env.plant``) may differ (current, parameter mismatch).
:meth:`PlantSpec.with_current` gives the same spec in a constant current (a model of
the water for a robust certificate).

The compiled kernels take :meth:`PlantSpec.kernel_args`, a plain tuple
``(dt, n_substeps, method, pk, u_max, du_max)`` (fields of :class:`PlantKernelArgs`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.control.input_box import InputBox
from aiauv_gym.model import packed


class PlantKernelArgs(NamedTuple):
    """The plant as the compiled certificate kernels take it (pass ``tuple(args)``).

    Attributes:
        dt: Control period [s].
        n_substeps: Integration substeps per period.
        method: Integration scheme code: 0 RK4, 1 BS3.
        pk: Packed model parameters (:mod:`aiauv_gym.model.packed`).
        u_max: Input limit [N, N m].
        du_max: Largest input change per period [N, N m].
    """

    dt: float
    n_substeps: int
    method: int
    pk: tuple
    u_max: float
    du_max: float


@dataclass(frozen=True, eq=False)
class PlantSpec:
    """The nominal plant of an env: period, integration, parameters, bounds.

    Attributes:
        dt: Control period [s].
        n_substeps: Integration substeps per period, ceil(dt / max_substep).
        integrator: ``"rk4"`` or ``"bs3"``.
        method: Its kernel code, 0 RK4, 1 BS3.
        params: Packed model parameters (the model's very object, named entries in
            :mod:`aiauv_gym.model.packed`; its current is the model's).
        box: The input and rate box (:class:`~aiauv_gym.control.input_box.InputBox`).
        rate_limit: Input rate bound [N/s, N m/s] (``box.du_max = rate_limit * dt``).
        sigma_min: Actuation bound: smallest allowed det(B B^T).
        joint_limits: (lower, upper) per joint [rad], read-only. Shape (n, 2).
        ee_offset: End-effector offset along the head link's x axis [m].
        n_state: State size (29).
        n_inputs: Input size m (15).
    """

    dt: float
    n_substeps: int
    integrator: str
    method: int
    params: tuple
    box: InputBox
    rate_limit: float
    sigma_min: float
    joint_limits: np.ndarray
    ee_offset: float
    n_state: int
    n_inputs: int

    @classmethod
    def of(cls, model, dt: float, rate_limit: float, sigma_min: float) -> PlantSpec:
        """The spec of ``model`` (an :class:`~aiauv_gym.model.AIAUV`) stepped every ``dt`` [s]."""
        limits = np.array(model.params.joint_limits, dtype=np.float64)
        limits.setflags(write=False)
        return cls(
            dt=float(dt),
            n_substeps=model.substeps(float(dt)),
            integrator=model.integrator,
            method=model.integrator_index,
            params=model.packed_params,
            box=InputBox(float(model.params.input_limit), float(rate_limit) * float(dt)),
            rate_limit=float(rate_limit),
            sigma_min=float(sigma_min),
            joint_limits=limits,
            ee_offset=float(model.ee_offset),
            n_state=int(model.n_state),
            n_inputs=int(model.n_inputs),
        )

    @property
    def u_max(self) -> float:
        """Input limit [N, N m]."""
        return self.box.u_max

    @property
    def du_max(self) -> float:
        """Largest input change per control period [N, N m]."""
        return self.box.du_max

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.joint_limits.shape[0]

    @property
    def current(self) -> np.ndarray:
        """Current the kernels integrate with, NWU world frame [m/s], a copy. Shape (3,)."""
        return self.params[packed.CURRENT].copy()

    def kernel_args(self) -> tuple:
        """``(dt, n_substeps, method, pk, u_max, du_max)`` (:class:`PlantKernelArgs`), a tuple."""
        return (self.dt, self.n_substeps, self.method, self.params, self.u_max, self.du_max)

    def with_current(self, velocity: object) -> PlantSpec:
        """The same spec in a constant current ``velocity`` [m/s] (NWU world frame, (3,)).

        The packed parameters are a new tuple (sharing every array but the current), so
        the model's own current is left alone.
        """
        v = as_vector(velocity, 3, "current velocity").copy()
        pk = self.params
        return replace(self, params=(*pk[: packed.CURRENT], v, *pk[packed.CURRENT + 1 :]))

    def __repr__(self) -> str:
        return (
            f"PlantSpec(dt={self.dt}, n_substeps={self.n_substeps}, integrator="
            f"{self.integrator!r}, u_max={self.u_max}, du_max={self.du_max}, "
            f"sigma_min={self.sigma_min}, current={self.current.tolist()})"
        )


__all__ = ["PlantKernelArgs", "PlantSpec"]
