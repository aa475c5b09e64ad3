r"""Backup-policy safety certificate: is an input safe *for all future time*?

An input ``u`` at state ``x`` (with the previous input ``u_prev`` held, because the
rate bound makes the held input a state of the closed loop) is **certified** when the
model, integrated exactly as the env integrates it (same scheme, same substeps, same
zero-order hold), keeps every barrier ``h_k >= margin_k`` at every substep of

1. one control period with ``u``, then
2. the *brake* backup policy, one control period at a time, until, after a period,
   the brake is inside the input and rate box (unclipped) and every barrier gap
   ``h_k - margin_k`` exceeds its *tail bound* ``tail_factor * q_k * sqrt(2 E) / K``
   (``E`` the kinetic energy, :math:`q_k` a bound of ``|h_dot_k| / ||zeta||_M``): from
   there the unclipped brake cannot carry a barrier below its margin before the
   vehicle is at rest (``docs/safety.md``).

The brake is the least-norm input that produces the damping force ``-K M zeta``,

.. math::

    u_b = \operatorname{clip}_{[u_{prev} - \Delta u,\, u_{prev} + \Delta u] \cap
          [-u_{max}, u_{max}]}\left(B^\top (B B^\top)^{-1} (-K M \zeta)\right),

so that, unclipped, ``B u_b = -K M zeta`` and the kinetic energy decays like
``exp(-2 K t)`` (its power is ``zeta^T B u_b = -2 K E``). It respects the env's input
and rate box by construction (:func:`aiauv_gym.control.input_box.box_interval`).
The barriers are the env's own safe set (:class:`~aiauv_gym.control.safe_set.SafeSet`,
canonical order): ``||p_e - c|| - (r + margin)`` per obstacle,
``det(B B^T) - sigma_min``, ``theta_i - theta_min`` and ``theta_max - theta_i``.

The rollout, the barrier values and the brake are one compiled kernel
(:func:`rollout`), which calls the model's own RK4/BS3 substep
(:func:`aiauv_gym.model.integrators.rk4_step`): its prediction of the env's next
state is bit for bit the env's (``tests/test_safety_filter.py``). The kernels take
three plain tuples: the plant (:meth:`PlantSpec.kernel_args
<aiauv_gym.control.plant.PlantSpec.kernel_args>`), the safe set
(:meth:`SafeSet.kernel_args <aiauv_gym.control.safe_set.SafeSet.kernel_args>`) and
the backup (:class:`BackupArgs`).

This is the certificate of the backup-CBF / gatekeeper family (Gurriet et al. 2020;
Chen, Jankovic and Ames 2021; Agrawal and Panagou 2023) specialised to a brake
backup; :class:`~aiauv_gym.wrappers.SafetyFilter` uses it to decide what is applied
(``docs/safety.md`` has the argument and its assumptions).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from aiauv_gym.control.input_box import box_interval
from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.control.safe_set import SafeSet
from aiauv_gym.model import actuation as act
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import integrators as integ
from aiauv_gym.model import kinematics as kin
from aiauv_gym.model import packed

index_gradient = act.actuation_index_gradient
"""Alias of :func:`aiauv_gym.model.actuation.actuation_index_gradient` (moved there)."""

_JIT = {"cache": True, "nogil": True}
_INLINE = {"inline": "always", **_JIT}  # small helpers of hot loops: no call overhead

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
        period_margins: Lowest ``h_k - margin_k`` of each period of the rollout.
            Shape (steps,).
        next_state: The model's state after the first period (the env's next state
            when the candidate is applied and the model is the plant), or ``None``
            where the rollout ended inside it. Shape (29,).
        states: The model's state after each completed period. Shape (completed, 29).
    """

    ok: bool
    min_barrier: float
    steps: int
    reason: str
    plan: np.ndarray
    period_margins: np.ndarray | None = None
    next_state: np.ndarray | None = None
    states: np.ndarray | None = None


_REASONS = ("certified", "barrier", "horizon", "diverged")


@njit(**_JIT)
def _cert_workspace(pk: tuple):
    """Scratch of the certificate kernels: G = B B^T, its Cholesky factor, vectors, flag.

    The vectors (rows of ``cws[2]``): M zeta, the backup's force, two solve scratches,
    the bias n(x) of the station-keeping backup.
    """
    nd = 6 + pk[packed.AXES].shape[0]
    return (
        np.empty((nd, nd)),
        np.zeros((nd, nd)),
        np.empty((5, nd)),
        np.empty((3, nd)),
        np.zeros(1, dtype=np.int64),
    )


@njit(**_JIT)
def _kinematics_ws(x: np.ndarray, pk: tuple, ws: tuple) -> None:
    """The unit quaternion, joint rotations and link Jacobians at x into ``ws``.

    The same arithmetic as :func:`aiauv_gym.model.dynamics.assemble_ws` (which also
    fills them), without the dynamics.
    """
    n = pk[packed.AXES].shape[0]
    quat = ws[dyn.WS_QUAT]
    norm = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for r in range(4):
        quat[r] = x[3 + r] / norm
    kin.joint_rotations_into(pk[packed.AXES], x[7 : 7 + n], ws[dyn.WS_ROTS])
    kin.link_jacobians_into(pk[packed.LENGTHS], pk[packed.AXES], ws[dyn.WS_ROTS], ws[dyn.WS_JAC])


@njit(**_INLINE)
def _actuation_ws(pk: tuple, ws: tuple, cws: tuple) -> float:
    """B, G = B B^T and G's Cholesky factor from the Jacobians in ``ws``; returns det G.

    Where Cholesky fails (G numerically singular) det G comes from LU, as
    ``np.linalg.det`` gives it, and the flag ``cws[4][0]`` is 0.
    """
    p = pk[packed.THRUSTER_LINKS].shape[0]
    b = ws[dyn.WS_B]
    dyn.actuator_matrix_into(
        ws[dyn.WS_JAC], pk[packed.THRUSTER_LINKS], pk[packed.THRUSTER_WRENCHES], b
    )
    g, low, flag = cws[0], cws[1], cws[4]
    nd = b.shape[0]
    for a in range(nd):  # G = Bt Bt^T + diag(0_6, I_n): the joint columns are (0; I)
        for c in range(a + 1):
            acc = 0.0
            for t in range(p):
                acc += b[a, t] * b[c, t]
            g[a, c] = acc
            g[c, a] = acc
    for j in range(6, nd):
        g[j, j] += 1.0
    if dyn.cholesky_into(g, low):
        flag[0] = 1
        det = 1.0
        for i in range(nd):
            det *= low[i, i] * low[i, i]
        return det
    flag[0] = 0
    return np.linalg.det(g)


@njit(**_JIT)
def _barriers_ws(
    x: np.ndarray, pk: tuple, ws: tuple, cws: tuple, safe_set: tuple, out: np.ndarray
) -> None:
    """Every env barrier at x into ``out`` from the kinematics ``ws`` holds for x.

    ``safe_set`` is :meth:`SafeSet.kernel_args` as a tuple; ``out`` in its canonical
    order (obstacles, actuation index, joint lower limits, joint upper limits).
    """
    ee_offset, centers, clearances, sigma_min, limits = safe_set
    n = pk[packed.AXES].shape[0]
    poses = ws[dyn.WS_POSES]
    kin.link_poses_into(pk[packed.LENGTHS], ws[dyn.WS_ROTS], x, ws[dyn.WS_QUAT], poses)
    head = poses[n]
    k = centers.shape[0]
    for i in range(k):
        d2 = 0.0
        for r in range(3):
            e = head[r, 3] + ee_offset * head[r, 0] - centers[i, r]
            d2 += e * e
        out[i] = math.sqrt(d2) - clearances[i]
    out[k] = _actuation_ws(pk, ws, cws) - sigma_min
    for j in range(n):
        out[k + 1 + j] = x[7 + j] - limits[j, 0]
        out[k + 1 + n + j] = limits[j, 1] - x[7 + j]


@njit(**_JIT)
def barrier_values(x: np.ndarray, pk: tuple, safe_set: tuple, out: np.ndarray) -> np.ndarray:
    """Every barrier of the safe set at x, in its canonical order.

    Args:
        x: State. Shape (29,).
        pk: Packed model parameters (:attr:`PlantSpec.params`).
        safe_set: ``tuple(SafeSet.kernel_args())``.
        out: Written with the values. Shape (k + 1 + 2n,).

    Returns:
        ``B(theta)``. Shape (6+n, p+n).
    """
    ws = dyn.make_workspace(pk)
    _kinematics_ws(x, pk, ws)
    _barriers_ws(x, pk, ws, _cert_workspace(pk), safe_set, out)
    return ws[dyn.WS_B]


@njit(**_INLINE)
def _momentum_ws(x: np.ndarray, pk: tuple, ws: tuple, mz: np.ndarray) -> float:
    """``M zeta`` into ``mz`` from M in ``ws``; returns the kinetic energy 0.5 zeta^T M zeta [J]."""
    n = pk[packed.AXES].shape[0]
    nd = 6 + n
    m_mat = ws[dyn.WS_M]
    zeta = x[7 + n :]
    energy = 0.0
    for i in range(nd):
        acc = 0.0
        for j in range(nd):
            acc += m_mat[i, j] * zeta[j]
        mz[i] = acc
        energy += zeta[i] * acc
    energy *= 0.5
    return energy


@njit(**_INLINE)
def _least_norm_in_box(
    ws: tuple,
    cws: tuple,
    tau: np.ndarray,
    y: np.ndarray,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
    u: np.ndarray,
) -> bool:
    """``B^+ tau = B^T (B B^T)^-1 tau`` clipped into the box around ``u_prev``, into ``u``.

    B from ``ws``, G's factor (or G, where it has none) from ``cws``; ``y`` is scratch.
    Returns whether the clip left every entry unchanged.
    """
    b = ws[dyn.WS_B]
    nd = b.shape[0]
    if cws[4][0] == 1:
        dyn.cho_solve_into(cws[1], tau, y)
    else:
        y[:] = np.linalg.solve(cws[0], tau)
    unclipped = True
    for j in range(u.shape[0]):
        acc = 0.0
        for i in range(nd):
            acc += b[i, j] * y[i]
        lo, hi = box_interval(u_prev[j], du_max, u_max)
        if acc < lo:
            acc = lo
            unclipped = False
        elif acc > hi:
            acc = hi
            unclipped = False
        u[j] = acc
    return unclipped


@njit(**_JIT)
def _backup_ws(
    x: np.ndarray,
    pk: tuple,
    ws: tuple,
    cws: tuple,
    gain: float,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
    u: np.ndarray,
    station: bool,
):
    """The backup into ``u`` from M, the bias (``ws``) and B, G's factor (``cws``) at x.

    The brake ``B^+ (-K M zeta)``, or with ``station`` the station-keeping backup
    ``B^+ (n(x) - K M zeta)`` of :mod:`aiauv_gym.wrappers.robust`, clipped into the box
    around ``u_prev``. Returns ``(unclipped, energy)``; ``u`` must not alias ``u_prev``.
    """
    vec = cws[2]
    mz, tau, y, bias = vec[0], vec[1], vec[2], vec[4]
    nd = mz.shape[0]
    if station:
        dyn.bias_ws(pk, ws, bias)
    energy = _momentum_ws(x, pk, ws, mz)
    if station:
        for i in range(nd):
            tau[i] = bias[i] - gain * mz[i]
    else:  # B^+ tau: the least-norm input that produces tau = -K M zeta
        for i in range(nd):
            tau[i] = -gain * mz[i]
    return _least_norm_in_box(ws, cws, tau, y, u_prev, du_max, u_max, u), energy


@njit(**_INLINE)
def _backup_terms(x: np.ndarray, pk: tuple):
    """Workspaces ``(ws, cws)`` holding the model terms, B and G's factor at x."""
    ws = dyn.make_workspace(pk)
    cws = _cert_workspace(pk)
    dyn.assemble_ws(x, pk, ws)
    dyn.jacobians_ws(pk, ws)
    _actuation_ws(pk, ws, cws)
    return ws, cws


@njit(**_INLINE)
def _backup_at(x, pk, station, gain, u_prev, du_max, u_max):
    """:func:`backup_input`'s body (inlined into it and :func:`brake_input`)."""
    ws, cws = _backup_terms(x, pk)
    u = np.empty(u_prev.shape[0])
    unclipped, energy = _backup_ws(x, pk, ws, cws, gain, u_prev, du_max, u_max, u, station)
    return u, unclipped, energy


@njit(**_JIT)
def backup_input(
    x: np.ndarray,
    pk: tuple,
    station: bool,
    gain: float,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
):
    """The backup at x after ``u_prev`` (see :func:`brake_input`): ``(u, unclipped, energy)``.

    ``station`` selects the station-keeping backup of :mod:`aiauv_gym.wrappers.robust`
    instead of the brake. The rollout's own arithmetic (bit for bit its backup at the
    same state).
    """
    return _backup_at(x, pk, station, gain, u_prev, du_max, u_max)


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

    Returns ``(u, unclipped, energy)``: whether the clip left it unchanged and the
    kinetic energy 0.5 zeta^T M zeta [J] at x. The rollout's own arithmetic (bit for
    bit its brake at the same state).
    """
    return _backup_at(x, pk, False, gain, u_prev, du_max, u_max)


@njit(**_INLINE)
def _inv_quad_unit(low: np.ndarray, c: int, y: np.ndarray) -> float:
    """e_c^T M^-1 e_c = ||L^-1 e_c||^2 for M = L L^T (forward substitution from row c)."""
    nd = low.shape[0]
    y[c] = 1.0 / low[c, c]
    acc = y[c] * y[c]
    for i in range(c + 1, nd):
        s = 0.0
        for m in range(c, i):
            s -= low[i, m] * y[m]
        y[i] = s / low[i, i]
        acc += y[i] * y[i]
    return acc


@njit(**_INLINE)
def _inv_quad(low: np.ndarray, a: np.ndarray, y: np.ndarray) -> float:
    """a^T M^-1 a = ||L^-1 a||^2 for M = L L^T."""
    nd = low.shape[0]
    acc = 0.0
    for i in range(nd):
        s = a[i]
        for m in range(i):
            s -= low[i, m] * y[m]
        y[i] = s / low[i, i]
        acc += y[i] * y[i]
    return acc


@njit(**_JIT)
def _tail_holds_ws(
    x: np.ndarray,
    pk: tuple,
    ws: tuple,
    cws: tuple,
    ee_offset: float,
    gaps: np.ndarray,
    k: int,
    scale: float,
) -> bool:
    """Whether every barrier gap ``h_i - margin_i`` exceeds ``scale * q_i`` at x.

    ``q_i = sqrt(a_i^T M^-1 a_i)`` bounds ``|h_dot_i| / ||zeta||_M`` at x (:math:`a_i` =
    dh_i/dzeta); obstacles use the whole end-effector position Jacobian (any direction
    to the centre): ``sqrt(tr(J_p M^-1 J_p^T))``. Every ``a^T M^-1 a`` is ``||L^-1 a||^2``
    with M's Cholesky factor from ``ws``. Cheapest checks first: joints, obstacles,
    then the actuation index (its gradient needs B's joint derivatives).
    """
    if ws[dyn.WS_FLAGS][0] != 1:
        return False  # M not factored (not numerically positive definite): no bound
    n = pk[packed.AXES].shape[0]
    nd = 6 + n
    low = ws[dyn.WS_LOW]
    y = cws[2][3]
    for j in range(n):
        q = scale * math.sqrt(max(_inv_quad_unit(low, 6 + j, y), 0.0))
        if gaps[k + 1 + j] < q or gaps[k + 1 + n + j] < q:
            return False
    if k > 0:
        head = ws[dyn.WS_JAC][n]
        # end-effector body Jacobian (linear rows): the head's, shifted by the tool offset
        jp = cws[3]
        for c in range(nd):
            jp[0, c] = head[0, c]
            jp[1, c] = head[1, c] + ee_offset * head[5, c]
            jp[2, c] = head[2, c] - ee_offset * head[4, c]
        tr = 0.0
        for r in range(3):
            tr += _inv_quad(low, jp[r], y)
        q = scale * math.sqrt(max(tr, 0.0))
        for i in range(k):
            if gaps[i] < q:
                return False
    grad = act.actuation_index_gradient(pk, x[7 : 7 + n])
    a = cws[2][2]
    for i in range(6):
        a[i] = 0.0
    for j in range(n):
        a[6 + j] = grad[j]
    g2 = _inv_quad(low, a, y)
    return gaps[k] >= scale * math.sqrt(max(g2, 0.0))


@njit(**_JIT)
def substep(x: np.ndarray, u: np.ndarray, h: float, method: int, pk: tuple) -> np.ndarray:
    """One model substep of length h, the env's scheme (0 RK4, 1 BS3)."""
    if method == 0:
        return integ.rk4_step(x, u, h, pk)
    return integ.bs3_step(x, u, h, pk)


@njit(**_JIT)
def predict(x: np.ndarray, u: np.ndarray, plant: tuple):
    """The state after one control period, by the rollout's own stepping code.

    ``plant`` is :meth:`PlantSpec.kernel_args`. Like the rollout, each substep's k1
    comes from the model terms evaluated at the substep's start for the barriers
    (``k1_ready``).
    """
    dt, n_sub, method, pk, _, _ = plant
    h = dt / n_sub
    ws = dyn.make_workspace(pk)
    x = x.copy()
    xn = np.empty(x.shape[0])
    dyn.assemble_ws(x, pk, ws)
    dyn.factor_ws(ws)
    for _ in range(n_sub):
        integ.substep_ws(x, u, h, method, pk, ws, xn, True)
        x, xn = xn, x
        dyn.assemble_ws(x, pk, ws)
        dyn.factor_ws(ws)
    return x


@njit(**_INLINE)
def _rollout_period(
    x: np.ndarray,
    xn: np.ndarray,
    u: np.ndarray,
    h: float,
    n_sub: int,
    method: int,
    pk: tuple,
    ws: tuple,
    cws: tuple,
    safe_set: tuple,
    vals: np.ndarray,
    margins: np.ndarray,
    row: int,
    lowest: float,
):
    """One control period of a rollout with u held: its substeps and barrier checks.

    Integrates x in place (the two state buffers swap; the current state is returned
    first), leaves the model terms, Jacobians and barriers of the period's end in
    ``ws`` and ``vals`` for the backup and the tail, and tracks the lowest
    ``h_i - margins[row, i]``. Returns ``(code, period, lowest, x, xn)``: code 0 the
    period completed, 1 a barrier fell below its margin, 3 the state diverged.
    """
    period = np.inf
    for _ in range(n_sub):
        integ.substep_ws(x, u, h, method, pk, ws, xn, True)
        x, xn = xn, x
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                return 3, period, lowest, x, xn
        dyn.assemble_ws(x, pk, ws)  # for the barriers, the backup and the next k1
        dyn.factor_ws(ws)
        dyn.jacobians_ws(pk, ws)
        _barriers_ws(x, pk, ws, cws, safe_set, vals)
        for i in range(vals.shape[0]):
            gap = vals[i] - margins[row, i]
            if gap < period:
                period = gap
        if period < lowest:
            lowest = period
        if lowest < 0.0:
            return 1, period, lowest, x, xn
    return 0, period, lowest, x, xn


@njit(**_JIT)
def _rollout_buffers(x0: np.ndarray, u0: np.ndarray, pk: tuple, nb: int):
    """A rollout's scratch from its start: ``(ws, cws, vals, gaps, x, xn, u, u_next)``.

    The model workspace assembled and factored at ``x0``; ``x`` and ``u`` copies of the
    start state and input, ``xn`` and ``u_next`` their swap partners, ``vals`` and
    ``gaps`` one entry per barrier.
    """
    ws = dyn.make_workspace(pk)
    cws = _cert_workspace(pk)
    x = x0.copy()
    dyn.assemble_ws(x, pk, ws)
    dyn.factor_ws(ws)
    return (
        ws,
        cws,
        np.empty(nb),
        np.empty(nb),
        x,
        np.empty(x.shape[0]),
        u0.copy(),
        np.empty(u0.shape[0]),
    )


@njit(**_JIT)
def _rollout_core(
    x0: np.ndarray,
    u0: np.ndarray,
    plant: tuple,
    safe_set: tuple,
    station: bool,
    backup: tuple,
    margins: np.ndarray,
    terminal: np.ndarray,
    plan: np.ndarray,
    period_min: np.ndarray,
    states: np.ndarray,
):
    """The rollout of :func:`rollout` and of :func:`aiauv_gym.wrappers.robust.station_rollout`.

    ``margins`` and ``terminal`` (the tail bound's margins after each period) have one
    row per period with ``station`` (the station-keeping backup), otherwise one row
    (the brake). Shape (rows, k + 1 + 2n).
    """
    dt, n_sub, method, pk, u_max, du_max = plant
    gain, tail_factor, max_steps = backup
    ee_offset = safe_set[0]
    nb = margins.shape[1]
    k = safe_set[1].shape[0]
    h = dt / n_sub
    stride = 1 if station else 0  # margin row of period s: s * stride
    ws, cws, vals, gaps, x, xn, u, u_next = _rollout_buffers(x0, u0, pk, nb)
    lowest = np.inf
    for step in range(max_steps):
        plan[step, :] = u
        row = step * stride
        code, period, lowest, x, xn = _rollout_period(
            x, xn, u, h, n_sub, method, pk, ws, cws, safe_set, vals, margins, row, lowest
        )
        period_min[step] = period
        if code:
            return code, lowest, step + 1
        states[step, :] = x
        unclipped, energy = _backup_ws(x, pk, ws, cws, gain, u, du_max, u_max, u_next, station)
        if unclipped:
            scale = tail_factor * math.sqrt(2.0 * max(energy, 0.0)) / gain
            for i in range(nb):
                gaps[i] = vals[i] - terminal[row, i]
            if _tail_holds_ws(x, pk, ws, cws, ee_offset, gaps, k, scale):
                return 0, lowest, step + 1
        u, u_next = u_next, u
    return 2, lowest, max_steps


@njit(**_JIT)
def rollout(
    x0: np.ndarray,
    u0: np.ndarray,
    plant: tuple,
    safe_set: tuple,
    margins: np.ndarray,
    backup: tuple,
    plan: np.ndarray,
    period_min: np.ndarray,
    states: np.ndarray,
):
    """Apply ``u0`` for one period, then brake until the tail bound holds.

    Args:
        x0: Start state. Shape (29,).
        u0: Candidate input, inside the box around the held input [N, N m]. Shape (m,).
        plant: :meth:`PlantSpec.kernel_args` ``(dt, n_substeps, method, pk, u_max,
            du_max)``.
        safe_set: ``tuple(SafeSet.kernel_args())`` ``(ee_offset, centers, clearances,
            sigma_min, limits)``.
        margins: Margin vector, canonical order. Shape (k + 1 + 2n,).
        backup: :class:`BackupArgs` as a tuple ``(brake_rate, tail_factor, max_steps)``.
        plan: Output: the inputs of each period, at least ``max_steps`` rows.
        period_min: Output: lowest ``h - margin`` of each period (``max_steps``,).
        states: Output: the state after each period, at least ``max_steps`` rows.

    At every substep every barrier must keep ``h_i >= margins_i``. After each period the
    rollout ends, certified, once the brake is inside the box (unclipped) and every
    barrier exceeds its tail bound ``tail_factor * q_i * sqrt(2 E) / K`` (module doc).

    One evaluation of the model terms at each substep's end state serves its barriers,
    the brake and the tail bound there and the next substep's first stage.

    Returns ``(code, min_margin, steps)``: code 0 certified, 1 barrier, 2 horizon,
    3 diverged; ``plan[:steps]`` holds the inputs used, ``period_min[:steps]`` the
    lowest ``h_i - margin_i`` of each period (down to the failure) and ``states[s]`` the
    state after period s, for every period completed.
    """
    m2 = margins[None, :]  # one row for every period (a view)
    return _rollout_core(x0, u0, plant, safe_set, False, backup, m2, m2, plan, period_min, states)


@njit(cache=True, nogil=True, parallel=True)
def rollout_batch(
    index: np.ndarray,
    x0: np.ndarray,
    u0: np.ndarray,
    dt: float,
    n_sub: int,
    method: int,
    pk: tuple,
    u_max: float,
    du_max: float,
    ee_offset: float,
    centers: np.ndarray,
    clearances: np.ndarray,
    sigma_min: float,
    limits: np.ndarray,
    margins: np.ndarray,
    backup: tuple,
    slot: np.ndarray,
    plan: np.ndarray,
    period_min: np.ndarray,
    states: np.ndarray,
    code: np.ndarray,
    lowest: np.ndarray,
    steps: np.ndarray,
    brake_if_failed: bool,
    u_prev: np.ndarray,
    brake: np.ndarray,
):  # pragma: no cover - compiled
    """:func:`rollout` of vehicles ``index`` of a batch, in parallel (``numba.prange``).

    ``(dt, n_sub, method, pk, u_max, du_max)`` is the plant (:meth:`PlantSpec.kernel_args`,
    flat: parallel loops take no nested tuples). Vehicle ``e = index[j]`` is certified
    exactly as ``rollout(x0[e], u0[e], plant,
    (ee_offset, centers[e], clearances[e], sigma_min, limits), margins[e], backup,
    ...)`` would certify it (the same :func:`_rollout_core`, so bit for bit); its
    outputs go to ``plan[slot[e], e]``, ``period_min[slot[e], e]``,
    ``states[slot[e], e]`` and ``code[e]``, ``lowest[e]``, ``steps[e]``. With
    ``brake_if_failed`` a vehicle whose rollout failed also gets its brake
    (:func:`brake_input` at ``x0[e]`` after ``u_prev[e]``) in ``brake[e]``.

    Shapes: ``x0`` (N, 29), ``u0``, ``u_prev``, ``brake`` (N, m), ``centers`` (N, k, 3),
    ``clearances`` (N, k), ``margins`` (N, k + 1 + 2n), ``plan`` (2, N, max_steps, m),
    ``period_min`` (2, N, max_steps), ``states`` (2, N, max_steps, 29).
    """
    for j in prange(index.shape[0]):
        _rollout_one(
            index[j],
            x0,
            u0,
            dt,
            n_sub,
            method,
            pk,
            u_max,
            du_max,
            ee_offset,
            centers,
            clearances,
            sigma_min,
            limits,
            margins,
            backup,
            slot,
            plan,
            period_min,
            states,
            code,
            lowest,
            steps,
            brake_if_failed,
            u_prev,
            brake,
        )


@njit(**_JIT)
def _rollout_one(
    e,
    x0,
    u0,
    dt,
    n_sub,
    method,
    pk,
    u_max,
    du_max,
    ee_offset,
    centers,
    clearances,
    sigma_min,
    limits,
    margins,
    backup,
    slot,
    plan,
    period_min,
    states,
    code,
    lowest,
    steps,
    brake_if_failed,
    u_prev,
    brake,
):  # pragma: no cover - compiled
    """Vehicle e of :func:`rollout_batch` ."""
    plant = (dt, n_sub, method, pk, u_max, du_max)
    s = slot[e]
    safe_set = (ee_offset, centers[e], clearances[e], sigma_min, limits)
    m2 = margins[e : e + 1]
    c, low, n_steps = _rollout_core(
        x0[e],
        u0[e],
        plant,
        safe_set,
        False,
        backup,
        m2,
        m2,
        plan[s, e],
        period_min[s, e],
        states[s, e],
    )
    code[e] = c
    lowest[e] = low
    steps[e] = n_steps
    if brake_if_failed and c != 0:
        u, _, _ = _backup_at(x0[e], pk, False, backup[0], u_prev[e], du_max, u_max)
        brake[e, :] = u


@njit(cache=True, nogil=True, parallel=True)
def barrier_values_batch(
    index: np.ndarray,
    x: np.ndarray,
    pk: tuple,
    ee_offset: float,
    centers: np.ndarray,
    clearances: np.ndarray,
    sigma_min: float,
    limits: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """:func:`barrier_values` of vehicles ``index`` into ``out[e]``.

    Vehicle e's safe set as in :func:`rollout_batch`. Shape of ``out`` (N, k + 1 + 2n).
    """
    for j in prange(index.shape[0]):
        _barrier_values_one(index[j], x, pk, ee_offset, centers, clearances, sigma_min, limits, out)


@njit(**_JIT)
def _barrier_values_one(e, x, pk, ee_offset, centers, clearances, sigma_min, limits, out):
    """Vehicle e of :func:`barrier_values_batch`."""  # pragma: no cover - compiled
    safe_set = (ee_offset, centers[e], clearances[e], sigma_min, limits)
    barrier_values(x[e], pk, safe_set, out[e])


def _same_bits(a: np.ndarray, b: object) -> bool:
    """Whether b, as float64, is a bit for bit (signed zeros included)."""
    b = np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


class BackupArgs(NamedTuple):
    """The brake backup as the compiled rollout takes it (pass ``tuple(args)``).

    Attributes:
        brake_rate: K [1/s] of the brake ``B^+ (-K M zeta)``.
        tail_factor: Safety factor of the tail bound (>= 1).
        max_steps: Longest rollout [control periods].
    """

    brake_rate: float
    tail_factor: float
    max_steps: int


class _CertifierBase:
    """The common part of the certifiers: safe set, rollout buffers, result, backup.

    Shared by :class:`BackupCertifier` and
    :class:`~aiauv_gym.wrappers.robust.RobustCertifier`.

    A subclass sets ``_pk``, ``_u_max``, ``_du_max``, ``brake_rate`` and ``max_steps``;
    ``_STATION`` selects its backup (:func:`backup_input`).
    """

    _STATION = False

    def _alloc_buffers(self, n_inputs: int, n_state: int) -> None:
        """The rollout's output buffers for ``max_steps`` periods."""
        self._plan = np.zeros((self.max_steps, n_inputs))
        self._period_min = np.zeros(self.max_steps)
        self._states = np.zeros((self.max_steps, n_state))

    def set_safe_set(self, safe_set: SafeSet) -> None:
        """Certify against ``safe_set`` (the env's, :attr:`AIAUVBaseEnv.safe_set`) from now on.

        Its kernel arguments (:meth:`SafeSet.kernel_args`) go to the compiled rollout,
        its :meth:`SafeSet.margin_vector` of the margins by kind becomes :attr:`margins`.
        """
        self.safe_set = safe_set
        self._set_args = safe_set.kernel_args().as_tuple()
        self._margins = safe_set.margin_vector(self._margin_by_kind)

    def set_obstacles(self, obstacles, obstacle_margin: float) -> None:
        """Install other obstacles (centre [m], radius [m]) and their margin [m]."""
        self.set_safe_set(self.safe_set.with_obstacles(obstacles, obstacle_margin))

    @property
    def margins(self) -> np.ndarray:
        """The (base) margin of every barrier, in the env's barrier order. Shape (k + 1 + 2n,)."""
        return self._margins.copy()

    def _result(self, code: int, lowest: float, steps: int) -> Certificate:
        """The :class:`Certificate` of a rollout's outcome and its buffers (copied)."""
        completed = steps if code in (0, 2) else steps - 1  # periods run to their end
        states = self._states[:completed].copy()
        return Certificate(
            code == 0,
            float(lowest),
            int(steps),
            _REASONS[code],
            self._plan[:steps].copy(),
            self._period_min[:steps].copy(),
            states[0].copy() if completed else None,
            states,
        )

    def brake(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The backup input at state ``x`` after ``u_prev`` (inside the box)."""
        u, *_ = backup_input(
            np.asarray(x, dtype=np.float64),
            self._pk,
            self._STATION,
            self.brake_rate,
            np.asarray(u_prev, dtype=np.float64),
            self._du_max,
            self._u_max,
        )
        return u

    def alternative(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """Another backup input to certify where the brake is not: here none.

        The robust certifier's: :meth:`RobustCertifier.alternative`.
        """
        return None

    def barrier_values(self, x: np.ndarray) -> np.ndarray:
        """The env's barrier values at x, computed by the certificate's kernel."""
        vals = np.empty(self._margins.shape[0])
        barrier_values(np.asarray(x, dtype=np.float64), self._pk, self._set_args, vals)
        return vals


class BackupCertifier(_CertifierBase):
    """Certify inputs of an AIAUV env against its own barriers with the brake backup.

    Args:
        env: The unwrapped AIAUV env; only its :attr:`~AIAUVBaseEnv.plant_spec` and
            :attr:`~AIAUVBaseEnv.safe_set` are read (:meth:`from_specs` takes those
            directly).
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
        self._setup(env.plant_spec, env.safe_set, margins, brake_rate, tail_factor, max_steps)

    @classmethod
    def from_specs(
        cls,
        plant: PlantSpec,
        safe_set: SafeSet,
        margins: dict[str, float] | None = None,
        brake_rate: float = DEFAULT_BRAKE_RATE,
        tail_factor: float = DEFAULT_TAIL_FACTOR,
        max_steps: int = DEFAULT_MAX_STEPS,
    ) -> BackupCertifier:
        """A certifier of ``plant`` (e.g. :meth:`PlantSpec.with_current`) and ``safe_set``."""
        out = cls.__new__(cls)
        out._setup(plant, safe_set, margins, brake_rate, tail_factor, max_steps)
        return out

    def _setup(self, plant, safe_set, margins, brake_rate, tail_factor, max_steps) -> None:
        self.plant = plant
        self._plant_args = plant.kernel_args()
        self._pk = plant.params
        self._u_max, self._du_max = plant.u_max, plant.du_max  # floats: no lookups per call
        self.brake_rate = float(brake_rate)
        self.tail_factor = float(tail_factor)
        self.max_steps = int(max_steps)
        self._margin_by_kind = {} if margins is None else dict(margins)
        self._alloc_buffers(plant.n_inputs, plant.n_state)
        self._last_ok: tuple | None = None
        self.set_safe_set(safe_set)

    def backup_args(self) -> BackupArgs:
        """The brake backup's settings as the rollout takes them."""
        return BackupArgs(self.brake_rate, self.tail_factor, self.max_steps)

    def set_safe_set(self, safe_set: SafeSet) -> None:
        """Certify against ``safe_set`` (the env's, :attr:`AIAUVBaseEnv.safe_set`) from now on.

        Its kernel arguments (:meth:`SafeSet.kernel_args`) go to the compiled rollout,
        its :meth:`SafeSet.margin_vector` of the margins by kind becomes :attr:`margins`.
        """
        self._last_ok = None
        super().set_safe_set(safe_set)

    def certify(
        self, x: np.ndarray, u: np.ndarray, margins: np.ndarray | None = None
    ) -> Certificate:
        """Certify input ``u`` (already inside the env's box) at state ``x``.

        Args:
            x: State. Shape (29,).
            u: Candidate input [N, N m]. Shape (15,).
            margins: Per-barrier margins for this call (default :attr:`margins`).
        """
        u = np.array(u, dtype=np.float64)
        margins = self._margins if margins is None else np.array(margins, dtype=np.float64)
        if self._plan.shape[0] != self.max_steps:  # max_steps changed after construction
            self._alloc_buffers(self._plan.shape[1], self._states.shape[1])
        code, lowest, steps = rollout(
            x,
            u,
            self._plant_args,
            self._set_args,
            margins,
            (self.brake_rate, self.tail_factor, self.max_steps),
            self._plan,
            self._period_min,
            self._states,
        )
        result = self._result(code, lowest, steps)
        if result.ok:
            self._last_ok = (margins.copy(), self._config(), result)
        return result

    def _config(self) -> tuple:
        """Everything besides (x, u, margins) that a rollout depends on."""
        current = self._pk[dyn.CURRENT]
        return (
            self.brake_rate,
            self.tail_factor,
            self.max_steps,
            float(current[0]),
            float(current[1]),
            float(current[2]),
        )

    def continuation(
        self, x: np.ndarray, u_prev: np.ndarray, margins: np.ndarray | None = None
    ) -> Certificate | None:
        """The brake's certificate at x, if it is the tail of the last certified rollout.

        When the last successful certificate (of :meth:`certify`, or one returned
        here) started with ``u_prev``, lasted at least two periods, predicted exactly
        ``x`` after its first period (bit for bit: the env applied ``u_prev`` and the
        model is the plant), and used the same margins, obstacles and settings, then
        ``certify(x, brake(x, u_prev), margins)`` would re-simulate that rollout's
        remaining periods with the same inputs: this returns that certificate without
        the rollout (same ok, steps, min_barrier, plan, states). It becomes the last
        certificate, so a brake that keeps being applied follows one plan to its end.
        Otherwise ``None``.
        """
        if self._last_ok is None:
            return None
        m_old, config, old = self._last_ok
        margins = self._margins if margins is None else np.asarray(margins, dtype=np.float64)
        if (
            old.steps < 2
            or old.next_state is None
            or config != self._config()
            or not _same_bits(old.plan[0], u_prev)
            or not _same_bits(old.next_state, x)
            or not _same_bits(m_old, margins)
        ):
            return None
        tail = old.period_margins[1:].copy()
        states = old.states[1:].copy()
        result = Certificate(
            True,
            float(tail.min()),
            old.steps - 1,
            "certified",
            old.plan[1:].copy(),
            tail,
            states[0].copy(),
            states,
        )
        self._last_ok = (m_old, config, result)
        return result

    def share_prediction(self, model, x: np.ndarray, u: np.ndarray, next_state: np.ndarray) -> bool:
        """Hand ``model`` a certificate's first period, so its next step need not redo it.

        Only where ``model`` is the model this certifier integrates (the same packed
        parameters object, hence the same current, with the same scheme and substeps
        per period): then the rollout's first period is ``model.step(x, u, dt)`` bit for
        bit (``tests/test_safety_filter.py``) and
        :meth:`~aiauv_gym.model.AIAUV.remember_step` returns it. A plant with other
        parameters (model mismatch, current) is not handed anything.

        Returns:
            Whether the prediction was handed over.
        """
        plant = self.plant
        if (
            getattr(model, "packed_params", None) is not self._pk
            or model.integrator_index != plant.method
            or model.substeps(plant.dt) != plant.n_substeps
        ):
            return False
        model.remember_step(x, u, plant.dt, next_state)
        return True

    def predict(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state one control period after x with u, as the rollout predicts it."""
        u = np.ascontiguousarray(u, dtype=np.float64)
        return predict(np.array(x, dtype=np.float64), u, self._plant_args)
