r"""Backup-policy safety certificate: is an input safe *for all future time*?

An input ``u`` at state ``x`` (with the previous input ``u_prev`` held, because the
rate bound makes the held input a state of the closed loop) is **certified** when the
model, integrated exactly as the env integrates it (same scheme, same substeps, same
zero-order hold), keeps every barrier ``h_k >= margin_k`` at every substep of

1. one control period with ``u``, then
2. the *brake* backup policy, one control period at a time, until the vehicle is at
   rest: every entry of the generalised velocity at most ``rest_speed`` and every
   barrier above its terminal margin.

The brake is the passive damping injection

.. math::

    u_b = \operatorname{clip}_{[u_{prev} - \Delta u,\, u_{prev} + \Delta u] \cap
          [-u_{max}, u_{max}]}\left(-K\, B(\theta)^\top \zeta\right),

whose power on the vehicle is ``zeta^T B u_b = -(B^T zeta)^T K (B^T zeta) <= 0`` when
it is not clipped: every thruster pushes against its own line of motion, every joint
motor against its rate. It respects the env's input and rate box by construction.
The barriers are the env's own: ``||p_e - c|| - (r + margin)`` per obstacle,
``det(B B^T) - sigma_min``, ``theta_i - theta_min`` and ``theta_max - theta_i``.

The rollout, the barrier values and the brake are one compiled kernel
(:func:`rollout`), which calls the model's own RK4/BS3 substep
(:func:`aiauv_gym.model.integrators.rk4_step`): its prediction of the env's next
state is bit for bit the env's (``tests/test_safety_certificate.py``).

This is the certificate of the backup-CBF / gatekeeper family (Gurriet et al. 2020;
Chen, Jankovic and Ames 2021; Agrawal and Panagou 2023) specialised to a brake
backup; :class:`~aiauv_gym.wrappers.SafetyFilter` uses it to decide what is applied
(``docs/safety.md`` has the argument and its assumptions).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from aiauv_gym.model import actuation as act
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import integrators as integ
from aiauv_gym.model import kinematics as kin
from aiauv_gym.model.actuation import gram_determinant

_JIT = {"cache": True, "nogil": True}

DEFAULT_BRAKE_RATE = 8.0
"""K [1/s] of the brake: kinetic energy decays like exp(-2 K t) while it is unclipped."""
DEFAULT_TAIL_FACTOR = 2.0
"""Safety factor of the tail bound over its first-order value (``docs/safety.md``)."""
DEFAULT_MAX_STEPS = 60
"""Longest rollout [control periods] (6 s at the envs' 0.1 s)."""


class Certificate(NamedTuple):
    """Outcome of one certification.

    Attributes:
        ok: Every barrier stayed >= its margin until rest (within ``max_steps``).
        min_barrier: Lowest ``h_k - margin_k`` seen along the rollout (down to the
            first failure, if any).
        steps: Control periods simulated (the candidate's included).
        reason: ``"certified"``, ``"barrier"`` (a barrier fell below its margin),
            ``"horizon"`` (not at rest within ``max_steps``) or ``"diverged"``.
        plan: The inputs of the rollout, one row per control period (the candidate
            first, then the brake's). Shape (steps, m).
    """

    ok: bool
    min_barrier: float
    steps: int
    reason: str
    plan: np.ndarray


_REASONS = ("certified", "barrier", "horizon", "diverged")


@njit(**_JIT)
def barrier_values(
    x: np.ndarray,
    pk: tuple,
    ee_offset: float,
    centers: np.ndarray,
    clearances: np.ndarray,
    sigma_min: float,
    limits: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """Every env barrier at x, in the env's order (obstacles, index, lower, upper).

    Writes ``out`` (shape (k + 1 + 2n,)) and returns ``B(theta)`` (shape (6+n, p+n)).
    """
    n = pk[1].shape[0]
    rots = kin.joint_rotations(pk[1], x[7 : 7 + n])
    q = x[3:7] / math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    poses = kin.link_poses(pk[0], rots, x[:3].copy(), q)
    head = poses[n]
    k = centers.shape[0]
    for i in range(k):
        d2 = 0.0
        for r in range(3):
            e = head[r, 3] + ee_offset * head[r, 0] - centers[i, r]
            d2 += e * e
        out[i] = math.sqrt(d2) - clearances[i]
    jac = kin.link_jacobians(pk[0], pk[1], rots)
    b = dyn.actuator_matrix(jac, pk[7], pk[8])
    out[k] = gram_determinant(b) - sigma_min
    for j in range(n):
        out[k + 1 + j] = x[7 + j] - limits[j, 0]
        out[k + 1 + n + j] = limits[j, 1] - x[7 + j]
    return b


@njit(**_JIT)
def brake_input(
    x: np.ndarray,
    pk: tuple,
    gain: float,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
):
    """The brake ``B^+ (-K M zeta)`` clipped into the input and rate box around ``u_prev``.

    Returns ``(u, unclipped, m_inv, jac, energy)``: whether the clip left it unchanged,
    M^-1, the link Jacobians and the kinetic energy 0.5 zeta^T M zeta [J] at x.
    """
    n = pk[1].shape[0]
    m_mat, _, jac, _ = dyn.generalized_terms(x, pk)
    b = dyn.actuator_matrix(jac, pk[7], pk[8])
    zeta = x[7 + n :]
    mz = m_mat @ zeta
    energy = 0.5 * (zeta @ mz)
    # B^+ tau = B^T (B B^T)^-1 tau: the least-norm input that produces tau = -K M zeta
    tau = -gain * mz
    u = b.T @ np.linalg.solve(b @ b.T, tau)
    unclipped = True
    for j in range(u.shape[0]):
        lo = max(u_prev[j] - du_max, -u_max)
        hi = min(u_prev[j] + du_max, u_max)
        if u[j] < lo:
            u[j] = lo
            unclipped = False
        elif u[j] > hi:
            u[j] = hi
            unclipped = False
    return u, unclipped, np.linalg.inv(m_mat), jac, energy


@njit(**_JIT)
def tail_holds(
    x: np.ndarray,
    pk: tuple,
    ee_offset: float,
    m_inv: np.ndarray,
    jac: np.ndarray,
    gaps: np.ndarray,
    k: int,
    scale: float,
) -> bool:
    """Whether every barrier gap ``h_i - margin_i`` exceeds ``scale * q_i``.

    ``q_i = sqrt(a_i^T M^-1 a_i)`` bounds ``|h_dot_i| / ||zeta||_M`` at x (``a_i`` =
    dh_i/dzeta); obstacles use the whole end-effector position Jacobian (any direction
    to the centre): ``sqrt(tr(J_p M^-1 J_p^T))``. Cheapest checks first: joints,
    obstacles, then the actuation index (its gradient costs a 14 x 14 eigensolve).
    """
    n = pk[1].shape[0]
    nd = 6 + n
    for j in range(n):
        q = scale * math.sqrt(max(m_inv[6 + j, 6 + j], 0.0))
        if gaps[k + 1 + j] < q or gaps[k + 1 + n + j] < q:
            return False
    if k > 0:
        head = jac[n]
        # end-effector body Jacobian (linear rows): the head's, shifted by the tool offset
        jp = np.empty((3, nd))
        for c in range(nd):
            jp[0, c] = head[0, c]
            jp[1, c] = head[1, c] + ee_offset * head[5, c]
            jp[2, c] = head[2, c] - ee_offset * head[4, c]
        tr = 0.0
        for r in range(3):
            row = jp[r]
            tr += row @ (m_inv @ row)
        q = scale * math.sqrt(max(tr, 0.0))
        for i in range(k):
            if gaps[i] < q:
                return False
    bm, dbm, _ = act.thruster_columns(pk, x[7 : 7 + n], False)
    _, grad = act._adjugate_gradient(bm, dbm)
    g2 = 0.0
    for i in range(n):
        for j in range(n):
            g2 += grad[i] * m_inv[6 + i, 6 + j] * grad[j]
    return gaps[k] >= scale * math.sqrt(max(g2, 0.0))


@njit(**_JIT)
def substep(x: np.ndarray, u: np.ndarray, h: float, method: int, pk: tuple) -> np.ndarray:
    """One model substep of length h, the env's scheme (0 RK4, 1 BS3)."""
    if method == 0:
        return integ.rk4_step(x, u, h, pk)
    return integ.bs3_step(x, u, h, pk)


@njit(**_JIT)
def predict(x: np.ndarray, u: np.ndarray, dt: float, n_sub: int, method: int, pk: tuple):
    """The state after one control period, by the rollout's own stepping code."""
    h = dt / n_sub
    for _ in range(n_sub):
        x = substep(x, u, h, method, pk)
    return x


@njit(**_JIT)
def rollout(
    x0: np.ndarray,
    u0: np.ndarray,
    dt: float,
    n_sub: int,
    method: int,
    pk: tuple,
    ee_offset: float,
    centers: np.ndarray,
    clearances: np.ndarray,
    sigma_min: float,
    limits: np.ndarray,
    margins: np.ndarray,
    gain: float,
    tail_factor: float,
    du_max: float,
    u_max: float,
    max_steps: int,
    plan: np.ndarray,
):
    """Apply ``u0`` for one period, then brake until the tail bound holds.

    At every substep every barrier must keep ``h_i >= margins_i``. After each period the
    rollout ends, certified, once the brake is inside the box (unclipped) and every
    barrier exceeds its tail bound ``tail_factor * q_i * sqrt(2 E) / K`` (module doc).

    Returns ``(code, min_margin, steps)``: code 0 certified, 1 barrier, 2 horizon,
    3 diverged; ``plan[:steps]`` holds the inputs used.
    """
    nb = margins.shape[0]
    k = centers.shape[0]
    h = dt / n_sub
    vals = np.empty(nb)
    gaps = np.empty(nb)
    x = x0.copy()
    u = u0.copy()
    lowest = np.inf
    for step in range(max_steps):
        plan[step, :] = u
        for _ in range(n_sub):
            x = substep(x, u, h, method, pk)
            for i in range(x.shape[0]):
                if not math.isfinite(x[i]):
                    return 3, lowest, step + 1
            barrier_values(x, pk, ee_offset, centers, clearances, sigma_min, limits, vals)
            for i in range(nb):
                gap = vals[i] - margins[i]
                if gap < lowest:
                    lowest = gap
            if lowest < 0.0:
                return 1, lowest, step + 1
        u_next, unclipped, m_inv, jac, energy = brake_input(x, pk, gain, u, du_max, u_max)
        if unclipped:
            scale = tail_factor * math.sqrt(2.0 * max(energy, 0.0)) / gain
            for i in range(nb):
                gaps[i] = vals[i] - margins[i]
            if tail_holds(x, pk, ee_offset, m_inv, jac, gaps, k, scale):
                return 0, lowest, step + 1
        u = u_next
    return 2, lowest, max_steps


class BackupCertifier:
    """Certify inputs of an AIAUV env against its own barriers with the brake backup.

    Args:
        env: The unwrapped AIAUV env (its ``model``, ``dt``, ``obstacles``,
            ``sigma_min``, ``obstacle_margin``, ``input_limit``, ``du_max``).
        margins: Margin per barrier kind that the rollout must keep, keys
            ``"obstacle"`` [m], ``"actuation_index"`` [-], ``"joint_limits"`` [rad];
            missing keys are 0 (the env's own barrier h >= 0). A disturbance bound
            needs more (``docs/safety.md``).
        brake_rate: K [1/s] of the brake ``B^+ (-K M zeta)``: the kinetic energy decays
            like ``exp(-2 K t)`` while the brake is unclipped.
        tail_factor: Safety factor on the tail bound (>= 1).
        max_steps: Longest rollout, in control periods.
    """

    def __init__(
        self,
        env,
        margins: dict[str, float] | None = None,
        brake_rate: float = DEFAULT_BRAKE_RATE,
        tail_factor: float = DEFAULT_TAIL_FACTOR,
        max_steps: int = DEFAULT_MAX_STEPS,
    ) -> None:
        model = env.model
        self._pk = model._pk
        self._method = int(model._method)
        self._n_sub = max(1, math.ceil(env.dt / model.max_substep - 1e-9))
        self._dt = float(env.dt)
        self._ee_offset = float(model._ee_offset)
        self._limits = np.ascontiguousarray(model.params.joint_limits, dtype=np.float64)
        self._sigma_min = float(env.sigma_min)
        self._u_max = float(env.input_limit)
        self._du_max = float(env.du_max)
        self.brake_rate = float(brake_rate)
        self.tail_factor = float(tail_factor)
        self.max_steps = int(max_steps)
        self._margin_by_kind = {} if margins is None else dict(margins)
        self._plan = np.zeros((self.max_steps, model.n_inputs))
        self.set_obstacles(env.obstacles, env.obstacle_margin)

    def set_obstacles(self, obstacles, obstacle_margin: float) -> None:
        """Install the env's obstacles (centre [m], radius [m]) and their margin [m]."""
        k = len(obstacles)
        self._centers = np.array([np.asarray(c, float) for c, _ in obstacles]).reshape(k, 3)
        self._clear = np.array([float(r) + float(obstacle_margin) for _, r in obstacles])
        n = self._limits.shape[0]
        by_kind = self._margin_by_kind
        self._margins = np.concatenate(
            [
                np.full(k, by_kind.get("obstacle", 0.0)),
                [by_kind.get("actuation_index", 0.0)],
                np.full(2 * n, by_kind.get("joint_limits", 0.0)),
            ]
        )

    @property
    def margins(self) -> np.ndarray:
        """The margin of every barrier, in the env's barrier order. Shape (k + 1 + 2n,)."""
        return self._margins.copy()

    def certify(
        self, x: np.ndarray, u: np.ndarray, margins: np.ndarray | None = None
    ) -> Certificate:
        """Certify input ``u`` (already inside the env's box) at state ``x``.

        Args:
            x: State. Shape (29,).
            u: Candidate input [N, N m]. Shape (15,).
            margins: Per-barrier margins for this call (default :attr:`margins`).
        """
        code, lowest, steps = rollout(
            x,
            np.ascontiguousarray(u, dtype=np.float64),
            self._dt,
            self._n_sub,
            self._method,
            self._pk,
            self._ee_offset,
            self._centers,
            self._clear,
            self._sigma_min,
            self._limits,
            self._margins if margins is None else np.ascontiguousarray(margins, dtype=np.float64),
            self.brake_rate,
            self.tail_factor,
            self._du_max,
            self._u_max,
            self.max_steps,
            self._plan,
        )
        return Certificate(
            code == 0, float(lowest), int(steps), _REASONS[code], self._plan[:steps].copy()
        )

    def predict(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state one control period after x with u, as the rollout predicts it."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        return predict(
            np.array(x, dtype=np.float64), u, self._dt, self._n_sub, self._method, self._pk
        )

    def brake(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The brake input at state ``x`` after ``u_prev`` (inside the box)."""
        u, *_ = brake_input(x, self._pk, self.brake_rate, u_prev, self._du_max, self._u_max)
        return u

    def barrier_values(self, x: np.ndarray) -> np.ndarray:
        """The env's barrier values at x, computed by the certificate's kernel."""
        vals = np.empty(self._margins.shape[0])
        barrier_values(
            x,
            self._pk,
            self._ee_offset,
            self._centers,
            self._clear,
            self._sigma_min,
            self._limits,
            vals,
        )
        return vals
