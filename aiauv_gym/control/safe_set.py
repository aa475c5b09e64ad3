r"""The safe set of an AIAUV env, and its input and rate box, written once.

Every safety layer of the package (the env's barrier values and cost, the task-mode
QP, :class:`~aiauv_gym.wrappers.SafetyFilter`'s projection and its backup
certificate) checks the same set

.. math::
    \mathcal{S} = \{x : \|p_e - c_i\| \ge r_i + \delta_{obs}\ \forall i,\
    \det(B B^T) \ge \sigma_{min},\ \theta_{min} \le \theta \le \theta_{max}\}

and the same inputs

.. math::
    \max(-u_{\max}, u_{k-1} - \Delta u_{\max}) \le u_k
    \le \min(u_{\max}, u_{k-1} + \Delta u_{\max}).

:class:`SafeSet` owns the first: the barriers, their **canonical order** (obstacles,
actuation index, joint lower limits, joint upper limits), the **kind** of every scalar
barrier (:data:`MARGIN_KINDS`), margins by kind turned into a margin vector in that
order, the two ways of tightening (below) and the arguments of the compiled barrier
kernels (:meth:`SafeSet.kernel_args`). :class:`InputBox` owns the second, with its
compiled twin :func:`box_interval` (the same arithmetic, bit for bit).

Names by type: a *margins* ``dict`` maps a kind to a value (``{"obstacle": 0.02}``,
missing kinds 0); a *margin vector* (``np.ndarray``, shape ``(size,)``) has one entry
per scalar barrier in the canonical order (:meth:`SafeSet.margin_vector`).

Two ways to tighten, kept apart on purpose (they round differently, and each user
relies on its own):

* :meth:`SafeSet.shrunk` (*a smaller set*): the clearances grow, sigma_min rises and
  the joint limits close in by the given margins; the barrier values are those of the
  smaller set. The safety filter's projection candidates use it.
* ``row_tightening`` of :meth:`SafeSet.barriers` (*tightened rows*): the set and its
  values stay, only the ECBF rows enforce ``h >= tightening``
  (:class:`~aiauv_gym.control.barriers.Barrier`). The task-mode QP uses it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np

from aiauv_gym.control.barriers import (
    ActuationIndexBarrier,
    Barrier,
    JointLimitBarriers,
    SphereObstacleBarrier,
)
from aiauv_gym.control.input_box import InputBox, box_interval
from aiauv_gym.errors import ConfigurationError

MARGIN_KINDS = ("obstacle", "actuation_index", "joint_limits")
"""The barrier kinds, in the canonical order: [m], [-] (det(B B^T)), [rad]."""

Obstacle = tuple[np.ndarray, float]
"""A sphere: centre [m] (NWU world frame, shape (3,)) and radius [m]."""


def check_margins(values: Mapping[str, float] | None, name: str = "margins") -> dict[str, float]:
    """A margins dict with every kind of :data:`MARGIN_KINDS` (missing kinds 0).

    Args:
        values: Margin per kind ([m], [-], [rad]), finite and >= 0; ``None`` for none.
        name: The argument's name, for the error message.

    Raises:
        ConfigurationError: For an unknown kind or a negative or non-finite value.
    """
    values = {} if values is None else dict(values)
    unknown = set(values) - set(MARGIN_KINDS)
    if unknown or any(not (float(v) >= 0 and math.isfinite(float(v))) for v in values.values()):
        raise ConfigurationError(
            f"{name} takes finite values >= 0 for {list(MARGIN_KINDS)}, got {values}"
        )
    return {k: float(values.get(k, 0.0)) for k in MARGIN_KINDS}


# ------------------------------------------------------------------ safe set
class BarrierKernelArgs(NamedTuple):
    """The safe set as the compiled barrier kernels take it.

    Pass :meth:`as_tuple` (a plain tuple: numba types it faster than a NamedTuple)
    or the fields one by one, in this order.

    Attributes:
        ee_offset: End-effector offset along the head link's x axis [m].
        centers: Obstacle centres, NWU world frame [m]. Shape (k, 3).
        clearances: Smallest allowed distance of the end-effector from each centre,
            radius + obstacle margin [m]. Shape (k,).
        sigma_min: Smallest allowed actuation index det(B B^T) [-].
        limits: Joint limits (lower, upper) [rad]. Shape (n, 2).
    """

    ee_offset: float
    centers: np.ndarray
    clearances: np.ndarray
    sigma_min: float
    limits: np.ndarray

    def as_tuple(self) -> tuple:
        """The fields as a plain tuple, in order."""
        return tuple(self)


class SafeSet:
    """The barriers of one env: obstacles, actuation index, joint limits.

    Built by the env from its model and keywords (:attr:`AIAUVBaseEnv.safe_set
    <aiauv_gym.envs.base.AIAUVBaseEnv.safe_set>`); one per episode (the obstacles
    change at reset: :meth:`with_obstacles`). Immutable: the tightened and per-episode
    variants are new objects.

    Args:
        model: The vehicle model (:class:`~aiauv_gym.model.AIAUV`): its packed
            parameters (actuation index) and end-effector offset.
        obstacles: Spheres ``(centre [m], radius [m])`` in the world frame.
        obstacle_margin: Clearance added to every radius [m].
        sigma_min: Smallest allowed actuation index det(B B^T).
        joint_limits: (lower, upper) per joint [rad], shape (n, 2); default the
            model's.
    """

    def __init__(
        self,
        model,
        obstacles: Sequence[tuple[Sequence[float], float]] = (),
        obstacle_margin: float = 0.02,
        sigma_min: float = 0.1,
        joint_limits: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.obstacle_margin = float(obstacle_margin)
        self.sigma_min = float(sigma_min)
        limits = model.params.joint_limits if joint_limits is None else joint_limits
        self.joint_limits = np.array(limits, dtype=float)
        self.joint_limits.setflags(write=False)
        self._obstacles: list[Obstacle] = [
            (np.asarray(c, dtype=float).copy(), float(r)) for c, r in obstacles
        ]
        self._static: list[Barrier] | None = None  # shared by with_obstacles copies
        self._default: list[Barrier] | None = None

    # ------------------------------------------------------------ layout
    @property
    def obstacles(self) -> list[Obstacle]:
        """Spheres (centre [m], radius [m]) in the world frame, copies."""
        return [(c.copy(), r) for c, r in self._obstacles]

    @property
    def n_obstacles(self) -> int:
        """Number of obstacle barriers k."""
        return len(self._obstacles)

    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.joint_limits.shape[0]

    @property
    def size(self) -> int:
        """Number of scalar barriers, k + 1 + 2n."""
        return self.n_obstacles + 1 + 2 * self.n_joints

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kind (:data:`MARGIN_KINDS`) of every scalar barrier, in canonical order."""
        k, n = self.n_obstacles, self.n_joints
        return ("obstacle",) * k + ("actuation_index",) + ("joint_limits",) * (2 * n)

    @property
    def names(self) -> list[str]:
        """Name of every scalar barrier, in canonical order (the env's ``info["barriers"]``)."""
        n = self.n_joints
        return (
            [f"obstacle{i + 1}" for i in range(self.n_obstacles)]
            + ["actuation_index"]
            + [f"joint{i + 1}_lower" for i in range(n)]
            + [f"joint{i + 1}_upper" for i in range(n)]
        )

    def margin_vector(self, margins: Mapping[str, float] | None) -> np.ndarray:
        """One margin per scalar barrier, in canonical order, from margins by kind.

        Args:
            margins: Margin per kind (missing kinds 0); checked by :func:`check_margins`.

        Returns:
            The margin vector. Shape (:attr:`size`,).
        """
        by_kind = check_margins(margins)
        k, n = self.n_obstacles, self.n_joints
        return np.concatenate(
            [
                np.full(k, by_kind["obstacle"]),
                [by_kind["actuation_index"]],
                np.full(2 * n, by_kind["joint_limits"]),
            ]
        )

    # -------------------------------------------------------- variants
    def with_obstacles(
        self,
        obstacles: Sequence[tuple[Sequence[float], float]],
        obstacle_margin: float | None = None,
    ) -> SafeSet:
        """The same set with other obstacles (and margin [m]); static barriers shared."""
        out = SafeSet.__new__(SafeSet)
        out.__dict__.update(self.__dict__)
        if obstacle_margin is not None:
            out.obstacle_margin = float(obstacle_margin)
        out._obstacles = [(np.asarray(c, dtype=float).copy(), float(r)) for c, r in obstacles]
        out._default = None
        if self._static is None:
            self._static = self._static_barriers()
        out._static = self._static
        return out

    def shrunk(self, margins: Mapping[str, float] | None) -> SafeSet:
        """A smaller set: every boundary moved inwards by its kind's margin.

        Clearances ``r + (obstacle_margin + m_obs)``, ``sigma_min + m_idx`` and joint
        limits ``(lower + m_jl, upper - m_jl)``: the barrier values are the smaller
        set's (module docstring: tightening). Not :meth:`with_obstacles`-shared.
        """
        t = check_margins(margins, "tightening")
        return SafeSet(
            self.model,
            self._obstacles,
            self.obstacle_margin + t["obstacle"],
            self.sigma_min + t["actuation_index"],
            self.joint_limits + np.array([t["joint_limits"], -t["joint_limits"]]),
        )

    # -------------------------------------------------------- barriers
    def barriers(
        self,
        gains: tuple[float, float] | Mapping[str, tuple[float, float]] | None = None,
        row_tightening: float | Mapping[str, float] = 0.0,
        kinds: Sequence[str] = MARGIN_KINDS,
    ) -> list[Barrier]:
        """The ECBF barrier objects of the set, in canonical order.

        With the defaults (gains (3, 4), no row tightening, every kind) the same
        objects are returned at every call (the env's).

        Args:
            gains: ECBF gains (k_0, k_1), for every kind or by kind (missing kinds
                (3, 4)).
            row_tightening: The rows enforce h >= this (module docstring), for every
                kind or by kind (missing kinds 0); the values stay the set's.
            kinds: The kinds to include (in canonical order whatever the order here).
        """
        default = gains is None and row_tightening == 0.0 and tuple(kinds) == MARGIN_KINDS
        if default and self._default is not None:
            return self._default
        g = _by_kind(gains, (3.0, 4.0))
        t = _by_kind(row_tightening, 0.0)
        out: list[Barrier] = []
        if "obstacle" in kinds:
            out += [
                SphereObstacleBarrier(
                    c,
                    r,
                    self.obstacle_margin,
                    name=f"obstacle{i + 1}",
                    gains=g["obstacle"],
                    tightening=t["obstacle"],
                )
                for i, (c, r) in enumerate(self._obstacles)
            ]
        if default:
            if self._static is None:
                self._static = self._static_barriers()
            out += self._static
            self._default = out
            return out
        if "actuation_index" in kinds:
            out.append(
                ActuationIndexBarrier(
                    self.model,
                    self.sigma_min,
                    gains=g["actuation_index"],
                    tightening=t["actuation_index"],
                )
            )
        if "joint_limits" in kinds:
            out.append(
                JointLimitBarriers(
                    self.joint_limits, gains=g["joint_limits"], tightening=t["joint_limits"]
                )
            )
        return out

    def _static_barriers(self) -> list[Barrier]:
        return [
            ActuationIndexBarrier(self.model, self.sigma_min),
            JointLimitBarriers(self.joint_limits),
        ]

    def values(self, ctx) -> np.ndarray:
        """Every barrier value h at the context's state, canonical order. Shape (size,)."""
        return np.concatenate([b.values(ctx) for b in self.barriers()])

    # ------------------------------------------------- compiled kernels
    def kernel_args(self) -> BarrierKernelArgs:
        """The set as the compiled barrier kernels take it (:class:`BarrierKernelArgs`).

        Fresh arrays; the certificate's kernels read them in canonical order.
        """
        k = self.n_obstacles
        return BarrierKernelArgs(
            float(self.model.ee_offset),
            np.array([c for c, _ in self._obstacles], dtype=float).reshape(k, 3),
            np.array([r + self.obstacle_margin for _, r in self._obstacles], dtype=float),
            self.sigma_min,
            np.ascontiguousarray(self.joint_limits, dtype=np.float64),
        )

    def __repr__(self) -> str:
        return (
            f"SafeSet(obstacles={self.n_obstacles}, obstacle_margin={self.obstacle_margin}, "
            f"sigma_min={self.sigma_min}, joints={self.n_joints})"
        )


def _by_kind(value, default):
    """``value`` for every kind, or a mapping by kind with ``default`` for missing kinds."""
    if value is None:
        return dict.fromkeys(MARGIN_KINDS, default)
    if isinstance(value, Mapping):
        unknown = set(value) - set(MARGIN_KINDS)
        if unknown:
            raise ConfigurationError(f"unknown barrier kinds {sorted(unknown)}; use {MARGIN_KINDS}")
        return {k: value.get(k, default) for k in MARGIN_KINDS}
    return dict.fromkeys(MARGIN_KINDS, value)


__all__ = [
    "MARGIN_KINDS",
    "BarrierKernelArgs",
    "InputBox",
    "SafeSet",
    "box_interval",
    "check_margins",
]
