r"""Robust certificate: station keeping against an estimated current, with computed margins.

:class:`~aiauv_gym.wrappers.SafetyFilter` with ``robust=True`` (or a
:class:`RobustSpec`) certifies with this module instead of the still-water brake of
:mod:`aiauv_gym.wrappers.certificate`. Three changes (``docs/safety.md``, "The robust
filter"):

1. **The model knows the water.** A
   :class:`~aiauv_gym.control.disturbance.DisturbanceObserver` runs on (feedback state,
   applied input, next feedback state) every step; the rollout predicts with
   :meth:`PlantSpec.with_current` of its estimate ``v_hat``.
2. **The backup holds station against the current.** Instead of braking relative to
   still water, the backup cancels the model's whole bias at the current and injects
   damping on the *ground-frame* generalised velocity,

   .. math::

       u_s = \operatorname{clip}_{box(u_{prev})}\Big(B^+\big(n(x; \hat v_c) - K M \zeta\big)\Big),
       \qquad B^+ = B^\top (B B^\top)^{-1},

   so that, while unclipped, ``M zeta_dot = B u_s - n = -K M zeta``: the model's
   generalised velocity decays exactly as ``zeta(t) = zeta_0 e^{-K t}``. Rest is zero
   ground velocity, held by the input that cancels the drag, ``B^+ n(x, 0; v_hat)``.
   The tail bound of the brake holds unchanged for this equilibrium: with
   ``||zeta(t)||_M`` decaying at rate K (to first order in the change of M), a barrier
   moves at most ``q_i sqrt(2E)/K`` after the rollout (``tail_factor`` on top).
3. **Margins are computed, not set.** The plant's generalised velocity obeys
   ``zeta_dot = -K zeta + M^{-1} Delta f`` under the same feedback (evaluated at the
   plant's own state), with ``Delta f`` the force the model misses: from the current's
   estimation error (``S delta_v``, ``S`` the acceleration sensitivity to the current,
   by finite differences of the model), its drift over the horizon (``current_rate``)
   and parameter mismatch (a fraction ``mismatch`` of the inertial, damping and thrust
   terms). Per degree of freedom the prediction error then obeys
   ``eps_dot = -K eps + a(t)`` (open loop, no contraction, in the candidate's first
   period), which integrates in closed form to a configuration error ``e_q(t)``
   (:func:`error_tube`); a sensor-noise bound enters as its initial value. Each
   barrier's margin along the rollout is its Lipschitz bound times ``e_q(t)``
   (:func:`barrier_lipschitz`): the tube of states the plant may be in, around the
   prediction. It shrinks as the estimate converges.

**Viability.** :func:`hold_input` is the least-norm input that cancels the bias at rest
in the estimated current; where it leaves the input box, a bounded least squares
(:func:`scipy.optimize.lsq_linear`) looks for any input in the box that does; if none
does, no controller can hold station and the filter says so
(``info["safety"]["viable"] = False``, counted per episode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from scipy.optimize import lsq_linear

from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.control.safe_set import SafeSet
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import actuation as act
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import packed
from aiauv_gym.wrappers.certificate import (
    Certificate,
    _backup_terms,
    _CertifierBase,
    _least_norm_in_box,
    _momentum_ws,
    _rollout_buffers,
    _rollout_core,
    _rollout_period,
    _same_bits,
    _tail_holds_ws,
    backup_input,
    predict,
)

_JIT = {"cache": True, "nogil": True}

DEFAULT_OBSERVER = {"bound_window_s": 1.0}
"""Observer settings of the robust filter: the drift part of the current's error bound
remembers 1 s (the estimator's own default, 5 s, keeps its convergence transient in
the bound for 5 s after it is over)."""


@dataclass(frozen=True)
class RobustSpec:
    """The disturbance class the robust certificate covers (defaults: the "ocean" train split).

    Attributes:
        current_speed: Largest current speed [m/s] (the ``"ocean"`` train split draws
            0-0.3 m/s).
        current_rate: Largest rate of change of the current [m/s^2] over a rollout (a
            Gauss-Markov current of 0.02 m/s std and 100 s correlation time moves by
            about 0.003 m/s per second; 0.005 covers it at about 1.7 sigma).
        mismatch: Largest relative error of the model's mass, added mass, damping and
            thruster gains (0.2: +-20 %).
        noise_std: Standard deviation per state entry [the entry's unit] of the sensed
            state the filter acts on, shape (29,) or ``None`` for the env's own (its
            ``observation_noise`` scaled by the randomisation, zero without noise).
        noise_sigmas: The noise bound is ``noise_sigmas * noise_std`` per entry.
        lipschitz_factor: Factor (>= 1) on the first-order Lipschitz bounds of the
            actuation index.
        hold_time: Time [s] after the end of a rollout that its terminal check covers:
            the plant may drift from the held station by the error tube that long
            (the next steps' certificates, with a better estimate, take over).
        observer: Keyword arguments of the
            :class:`~aiauv_gym.control.disturbance.DisturbanceObserver`.
        hold_configuration: The backup also holds the configuration where it began
            (:func:`hold_backup_input`: a critically damped PD on the generalised
            coordinates, stiffness ``(K/2)^2``), so that under a persistent force the
            model misses the plant settles at a bounded offset instead of creeping;
            ``False``: the velocity-only station keeping of :func:`station_input`.
    """

    current_speed: float = 0.3
    current_rate: float = 0.005
    mismatch: float = 0.2
    noise_std: Any = None
    noise_sigmas: float = 3.0
    lipschitz_factor: float = 1.5
    hold_time: float = 1.0
    observer: Any = None
    hold_configuration: bool = True

    def __post_init__(self) -> None:
        for name in ("current_speed", "current_rate", "mismatch", "noise_sigmas", "hold_time"):
            value = float(getattr(self, name))
            if not (value >= 0 and math.isfinite(value)):
                raise ConfigurationError(f"RobustSpec.{name} must be finite and >= 0, got {value}")
        if not self.mismatch < 1:
            raise ConfigurationError(f"RobustSpec.mismatch must be < 1, got {self.mismatch}")
        if not (self.lipschitz_factor >= 1 and math.isfinite(self.lipschitz_factor)):
            raise ConfigurationError(
                f"RobustSpec.lipschitz_factor must be >= 1, got {self.lipschitz_factor}"
            )


# ------------------------------------------------------------------ kernels
@njit(**_JIT)
def station_input(
    x: np.ndarray, pk: tuple, gain: float, u_prev: np.ndarray, du_max: float, u_max: float
):
    """The station-keeping backup at x after ``u_prev``: ``(u, unclipped, energy)``.

    ``B^+ (n(x) - K M zeta)`` clipped into the box around ``u_prev``, with the kinetic
    energy 0.5 zeta^T M zeta [J] (ground frame). The rollout's own arithmetic (bit for
    bit its backup at the same state).
    """
    return backup_input(x, pk, True, gain, u_prev, du_max, u_max)


@njit(**_JIT)
def hold_terms(x: np.ndarray, pk: tuple):
    """``(B, n(x, 0), M)`` at x with the velocity set to zero, in pk's current.

    ``n(x, 0)`` is the bias at rest relative to the ground: the drag of the current and
    the restoring forces, the generalised force an input must cancel to hold station.
    """
    n = pk[packed.AXES].shape[0]
    xr = x.copy()
    xr[7 + n :] = 0.0
    ws, _ = _backup_terms(xr, pk)
    bias = np.empty(6 + n)
    dyn.bias_ws(pk, ws, bias)
    return ws[dyn.WS_B].copy(), bias, ws[dyn.WS_M].copy()


@njit(**_JIT)
def station_rollout(
    x0: np.ndarray,
    u0: np.ndarray,
    plant: tuple,
    safe_set: tuple,
    margins: np.ndarray,
    terminal: np.ndarray,
    backup: tuple,
    plan: np.ndarray,
    period_min: np.ndarray,
    states: np.ndarray,
):
    """Apply ``u0`` for one period, then the station-keeping backup until the tail holds.

    The arguments and outputs of :func:`aiauv_gym.wrappers.certificate.rollout`, but
    ``margins`` has one row per period (shape (max_steps, k + 1 + 2n): the margins grow
    along the rollout with the error tube), the tail bound at the end of period s is
    checked against ``terminal[s]`` (the tube ``hold_time`` later) and the backup is
    :func:`station_input`'s.

    Returns ``(code, min_margin, steps)``: code 0 certified, 1 barrier, 2 horizon,
    3 diverged.
    """
    return _rollout_core(
        x0, u0, plant, safe_set, True, backup, margins, terminal, plan, period_min, states
    )


@njit(**_JIT)
def hold_error(x: np.ndarray, hold_q: np.ndarray, e: np.ndarray) -> None:
    """The configuration error of x from ``hold_q`` in zeta's coordinates, into ``e``.

    ``hold_q`` is a configuration (position [m], unit quaternion scalar first, joint
    angles [rad]; shape (7+n,)). ``e`` (shape (6+n,)): the base position error in the
    body frame ``R^T (p - p_h)`` [m], the attitude error ``2 sgn(eta_e) eps_e`` of
    ``q_e = q_h^* q`` [rad] (a rotation vector to first order) and the joint errors
    [rad]. Along the motion ``e_dot = zeta`` to first order in e (the base's is
    ``v - w x e_p``).
    """
    n = e.shape[0] - 6
    w, ux, uy, uz = x[3], x[4], x[5], x[6]
    nq = math.sqrt(w * w + ux * ux + uy * uy + uz * uz)
    w, ux, uy, uz = w / nq, ux / nq, uy / nq, uz / nq
    dx, dy, dz = x[0] - hold_q[0], x[1] - hold_q[1], x[2] - hold_q[2]
    # R^T d = d - 2 w (u x d) + 2 u x (u x d)
    c1x, c1y, c1z = uy * dz - uz * dy, uz * dx - ux * dz, ux * dy - uy * dx
    c2x, c2y, c2z = uy * c1z - uz * c1y, uz * c1x - ux * c1z, ux * c1y - uy * c1x
    e[0] = dx - 2.0 * w * c1x + 2.0 * c2x
    e[1] = dy - 2.0 * w * c1y + 2.0 * c2y
    e[2] = dz - 2.0 * w * c1z + 2.0 * c2z
    wh, hx, hy, hz = hold_q[3], hold_q[4], hold_q[5], hold_q[6]
    nh = math.sqrt(wh * wh + hx * hx + hy * hy + hz * hz)
    wh, hx, hy, hz = wh / nh, -hx / nh, -hy / nh, -hz / nh  # the conjugate
    we = wh * w - (hx * ux + hy * uy + hz * uz)
    sign = 2.0 if we >= 0.0 else -2.0
    e[3] = sign * (wh * ux + w * hx + hy * uz - hz * uy)
    e[4] = sign * (wh * uy + w * hy + hz * ux - hx * uz)
    e[5] = sign * (wh * uz + w * hz + hx * uy - hy * ux)
    for j in range(n):
        e[6 + j] = x[7 + j] - hold_q[7 + j]


@njit(**_JIT)
def _hold_backup_ws(
    x: np.ndarray,
    pk: tuple,
    ws: tuple,
    cws: tuple,
    gain: float,
    kp: float,
    hold_q: np.ndarray,
    e: np.ndarray,
    me: np.ndarray,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
    u: np.ndarray,
):
    """:func:`hold_backup_input` into ``u`` from the model terms at x (``ws``, ``cws``).

    ``e`` and ``me`` are scratch (6+n,). Returns ``(unclipped, energy, quad)``: the
    kinetic energy 0.5 zeta^T M zeta [J] and ``e^T M e`` of the hold error.
    """
    vec = cws[2]
    mz, tau, y, bias = vec[0], vec[1], vec[2], vec[4]
    nd = mz.shape[0]
    dyn.bias_ws(pk, ws, bias)
    energy = _momentum_ws(x, pk, ws, mz)
    hold_error(x, hold_q, e)
    m_mat = ws[dyn.WS_M]
    quad = 0.0
    for i in range(nd):
        acc = 0.0
        for j in range(nd):
            acc += m_mat[i, j] * e[j]
        me[i] = acc
        quad += e[i] * acc
    for i in range(nd):
        tau[i] = bias[i] - gain * mz[i] - kp * me[i]
    return _least_norm_in_box(ws, cws, tau, y, u_prev, du_max, u_max, u), energy, quad


@njit(**_JIT)
def hold_backup_input(
    x: np.ndarray,
    pk: tuple,
    gain: float,
    kp: float,
    hold_q: np.ndarray,
    u_prev: np.ndarray,
    du_max: float,
    u_max: float,
):
    """The station-keeping backup that also holds the configuration ``hold_q``.

    ``B^+ (n(x) - M (K zeta + K_p e))`` clipped into the box around ``u_prev``, with e
    the :func:`hold_error` of x: while unclipped the model's closed loop is
    ``zeta_dot = -K zeta - K_p e`` per degree of freedom (critically damped for
    ``K_p = K^2 / 4``), so a constant force the model misses, ``a`` per DOF in
    acceleration, leaves the plant at ``a / K_p`` from ``hold_q`` instead of
    creeping at ``a / K``. Returns ``(u, unclipped, energy, quad)`` (quad = e^T M e);
    the rollout's own arithmetic (bit for bit its backup at the same state).
    """
    ws, cws = _backup_terms(x, pk)
    nd = ws[dyn.WS_M].shape[0]
    u = np.empty(u_prev.shape[0])
    e, me = np.empty(nd), np.empty(nd)
    unclipped, energy, quad = _hold_backup_ws(
        x, pk, ws, cws, gain, kp, hold_q, e, me, u_prev, du_max, u_max, u
    )
    return u, unclipped, energy, quad


@njit(**_JIT)
def hold_rollout(
    x0: np.ndarray,
    u0: np.ndarray,
    plant: tuple,
    safe_set: tuple,
    margins: np.ndarray,
    terminal: np.ndarray,
    backup: tuple,
    hold_q: np.ndarray,
    fresh: bool,
    plan: np.ndarray,
    period_min: np.ndarray,
    states: np.ndarray,
):
    """:func:`station_rollout` with the configuration-holding backup.

    ``backup`` is ``(K, tail_factor, max_steps, K_p)``. The backup holds ``hold_q``,
    or with ``fresh`` the model's configuration at the end of the first period (where
    the backup begins). The tail: while unclipped the model's
    ``V = 0.5 zeta^T M zeta + 0.5 K_p e^T M e`` does not grow (to first order in the
    change of M), so ``||e(t)||_M <= sqrt(2 V / K_p)`` and a barrier moves at most
    ``q_i (sqrt(2 V / K_p) + ||e||_M)`` after the rollout (``tail_factor`` on top;
    q_i as in :func:`~aiauv_gym.wrappers.certificate.rollout`).

    Returns ``(code, min_margin, steps)``: code 0 certified, 1 barrier, 2 horizon,
    3 diverged.
    """
    dt, n_sub, method, pk, u_max, du_max = plant
    gain, tail_factor, max_steps, kp = backup
    ee_offset = safe_set[0]
    nb = margins.shape[1]
    k = safe_set[1].shape[0]
    n = pk[packed.AXES].shape[0]
    nd = 6 + n
    h = dt / n_sub
    ws, cws, vals, gaps, x, xn, u, u_next = _rollout_buffers(x0, u0, pk, nb)
    e, me = np.empty(nd), np.empty(nd)
    hq = hold_q.copy()
    lowest = np.inf
    for step in range(max_steps):
        plan[step, :] = u
        code, period, lowest, x, xn = _rollout_period(
            x, xn, u, h, n_sub, method, pk, ws, cws, safe_set, vals, margins, step, lowest
        )
        period_min[step] = period
        if code:
            return code, lowest, step + 1
        states[step, :] = x
        if step == 0 and fresh:
            for i in range(7 + n):
                hq[i] = x[i]
        unclipped, energy, quad = _hold_backup_ws(
            x, pk, ws, cws, gain, kp, hq, e, me, u, du_max, u_max, u_next
        )
        if unclipped:
            quad = max(quad, 0.0)
            reach = math.sqrt(2.0 * max(energy, 0.0) / kp + quad) + math.sqrt(quad)
            for i in range(nb):
                gaps[i] = vals[i] - terminal[step, i]
            if _tail_holds_ws(x, pk, ws, cws, ee_offset, gaps, k, tail_factor * reach):
                return 0, lowest, step + 1
        u, u_next = u_next, u
    return 2, lowest, max_steps


@njit(**_JIT)
def _state_terms_kernel(
    x: np.ndarray,
    plant: tuple,
    scratch: tuple,
    v_hat: np.ndarray,
    dv: float,
    current_rate: float,
    factor: float,
    ee_offset: float,
    k: int,
    w_geom: np.ndarray,
    prof: np.ndarray,
    e_q0: np.ndarray,
):
    """:meth:`RobustCertifier._state_terms` in one compiled call (the same equations).

    ``plant`` is the kernel tuple in the estimated current, ``scratch`` packed
    parameters whose current array is this kernel's to overwrite (the secants' model),
    ``w_geom`` the configuration-free rows of :func:`barrier_lipschitz` (its actuation
    index row is filled here), ``prof`` the tube's unit responses (6, steps).

    Returns:
        ``(b, bias0, u_hold, minv_b, hold_signed, w, cur_rows, noise_obstacle)``
        (``u_hold``: the least-norm input with ``B u = n(x, 0)``).
    """
    dt, n_sub, method, pk, u_max, du_max = plant
    n = pk[packed.AXES].shape[0]
    nd = 6 + n
    steps = prof.shape[1]
    xr = x.copy()
    xr[7 + n :] = 0.0
    ws, cws = _backup_terms(xr, pk)
    bias0 = np.empty(nd)
    dyn.bias_ws(pk, ws, bias0)
    b = ws[dyn.WS_B].copy()
    # the least-norm holding input B^T (B B^T)^-1 n(x, 0), by G's factor (viability)
    y = np.empty(nd)
    if cws[4][0] == 1:
        dyn.cho_solve_into(cws[1], bias0, y)
    else:
        y[:] = np.linalg.solve(cws[0], bias0)
    u_hold = b.T @ y
    minv = np.linalg.inv(ws[dyn.WS_M])
    minv_b = minv @ b
    hold_signed = minv @ bias0
    # the current's response: secants of the one-period prediction at rest, zero input
    u0 = np.zeros(b.shape[1])
    ref = predict(xr, u0, plant)[7 + n :]
    cur = scratch[packed.CURRENT]
    sp = (dt, n_sub, method, scratch, u_max, du_max)
    resp = np.empty((3, 2, nd))
    for j in range(3):
        for i in range(2):
            cur[:] = v_hat
            cur[j] += dv if i == 0 else -dv
            z = predict(xr, u0, sp)
            for d in range(nd):
                resp[j, i, d] = (z[7 + n + d] - ref[d]) / dt
    a_cur = np.zeros(nd)
    for d in range(nd):
        acc = 0.0
        for j in range(3):
            m = max(abs(resp[j, 0, d]), abs(resp[j, 1, d]))
            acc += m * m
        a_cur[d] = math.sqrt(acc)
    a_rate = a_cur / dv * current_rate
    # end-effector position Jacobian (rows 0-2 of J_e) from the head's body Jacobian
    head = ws[dyn.WS_JAC][n]
    jp = np.empty((3, nd))
    for c in range(nd):
        jp[0, c] = head[0, c]
        jp[1, c] = head[1, c] + ee_offset * head[5, c]
        jp[2, c] = head[2, c] - ee_offset * head[4, c]
    axis2 = 0.0
    for j in range(3):
        best = 0.0
        for i in range(2):
            acc = 0.0
            for r in range(3):
                t = 0.0
                for d in range(nd):
                    t += jp[r, d] * resp[j, i, d]
                acc += t * t
            best = max(best, math.sqrt(acc))
        axis2 += best * best
    axis_scale = math.sqrt(axis2)
    # Lipschitz weights: the geometric rows, the actuation index's gradient, the
    # end effector's column norms where smaller
    w = w_geom.copy()
    grad = act.actuation_index_gradient(pk, x[7 : 7 + n].copy())
    for j in range(n):
        w[k, 6 + j] = factor * abs(grad[j])
    for c in range(nd):
        col = factor * math.sqrt(jp[0, c] ** 2 + jp[1, c] ** 2 + jp[2, c] ** 2)
        for i in range(k):
            w[i, c] = min(w[i, c], col)
    nb = w.shape[0]
    cur_rows = np.empty((steps, nb))
    peak = 0.0
    for s in range(steps):
        held = prof[2, s] + prof[3, s]
        for i in range(nb):
            acc = 0.0
            for d in range(nd):
                acc += (held * a_cur[d] + prof[5, s] * a_rate[d]) * w[i, d]
            cur_rows[s, i] = acc
        peak = max(peak, abs(held) * axis_scale)
        for i in range(k):  # obstacles: the end effector's own displacement, plus drift
            acc = 0.0
            for d in range(nd):
                acc += prof[5, s] * a_rate[d] * w[i, d]
            cur_rows[s, i] = peak + acc
    # the sensed configuration's error on the obstacles, by blocks (2-norms)
    att_geom = 0.0
    for c in range(3, 6):
        att_geom = max(att_geom, w[0, c])
    fro = 0.0
    for r in range(3):
        for c in range(3, 6):
            fro += jp[r, c] * jp[r, c]
    att = min(att_geom, factor * math.sqrt(fro))
    pos = math.sqrt(e_q0[0] ** 2 + e_q0[1] ** 2 + e_q0[2] ** 2)
    ang = math.sqrt(e_q0[3] ** 2 + e_q0[4] ** 2 + e_q0[5] ** 2)
    joints = 0.0
    for d in range(6, nd):
        joints += w[0, d] * e_q0[d]
    return b, bias0, u_hold, minv_b, hold_signed, w, cur_rows, pos + att * ang + joints


@njit(**_JIT)
def _tube_rows(
    zeta: np.ndarray,
    u0: np.ndarray,
    minv_b: np.ndarray,
    hold_signed: np.ndarray,
    w: np.ndarray,
    cur_rows: np.ndarray,
    noise_obstacle: float,
    prof: np.ndarray,
    e_q0: np.ndarray,
    e_z0: np.ndarray,
    e1: np.ndarray,
    settings: tuple,
    base: np.ndarray,
    rows: np.ndarray,
    terminal: np.ndarray,
) -> None:
    """:meth:`RobustCertifier.tube` plus the base margins, into ``rows`` and ``terminal``.

    ``settings`` is ``(mu, dt, gain, k, kp)`` (``mu = mismatch / (1 - mismatch)``,
    ``kp`` the backup's hold stiffness, 0 without a hold); ``e1`` the bound on the
    model's hold error where the backup begins (zero for a fresh hold point);
    ``rows`` (max_steps, nb) gets the period ends, ``terminal`` the rows
    ``hold_time`` later.
    """
    mu, dt, gain, k, kp = settings
    nd = zeta.shape[0]
    nb = w.shape[0]
    steps = prof.shape[1]
    max_steps = rows.shape[0]
    late = steps - max_steps
    thrust = np.empty(nd)
    zeta1 = np.empty(nd)
    for d in range(nd):
        acc = 0.0
        for j in range(u0.shape[0]):
            acc += minv_b[d, j] * u0[j]
        thrust[d] = abs(acc - hold_signed[d])
        zeta1[d] = abs(zeta[d]) + thrust[d] * dt
    w0q = 0.0
    if k > 0:
        for d in range(nd):
            w0q += w[0, d] * e_q0[d]
    other = np.empty(nd)
    for s in range(steps):
        for d in range(nd):
            other[d] = prof[0, s] * e_q0[d] + prof[1, s] * e_z0[d] + prof[2, s] * (mu * thrust[d])
            if kp > 0.0:  # the hold: the model's own acceleration from (e1, zeta1) and
                # the mismatch on the holding force, a persistent force
                other[d] += (
                    prof[4, s] * (2.0 * mu * zeta1[d])
                    + prof[6, s] * (2.0 * mu * e1[d])
                    + prof[3, s] * (mu * abs(hold_signed[d]))
                )
            else:
                other[d] += prof[4, s] * (2.0 * mu * gain * zeta1[d])
        for i in range(nb):
            acc = 0.0
            for d in range(nd):
                acc += other[d] * w[i, d]
            val = cur_rows[s, i] + acc
            if i < k:
                val += (noise_obstacle - w0q) * prof[0, s]
            val += base[i]
            if s < max_steps:
                rows[s, i] = val
            if s >= late:
                terminal[s - late, i] = val


# ------------------------------------------------------------ error tube
def error_tube(
    dt: float,
    steps: int,
    gain: float,
    e_q0: np.ndarray,
    e_z0: np.ndarray,
    a_first: np.ndarray,
    a_const: np.ndarray,
    a_decay: np.ndarray,
    a_rate: np.ndarray,
    signed: bool = False,
) -> np.ndarray:
    r"""Bound on the configuration error of the plant around the rollout, per period end.

    Per degree of freedom (all arrays shape (6+n,), units of zeta and its rate):
    in the first period (the candidate held, no feedback) ``eps_dot <= a_first``; after
    it, under the backup's exact damping, ``eps_dot = -K eps + a(t)`` with
    ``a(t) = a_const + a_decay e^{-K s} + a_rate (dt + s)`` (s the time since the first
    period). The configuration error is the integral of the velocity error, from
    ``e_q0``; closed forms, no integration error.

    With ``signed=True`` the inputs may have either sign and the signed error is
    returned (the response is linear in them); otherwise they are bounds (>= 0).

    Returns:
        ``e_q`` at the end of each period. Shape (steps, 6+n); for bounds
        nondecreasing in time, so each row bounds the error inside its period.
    """
    out = np.empty((steps, e_q0.shape[0]))
    k = float(gain)
    ez1 = e_z0 + a_first * dt
    eq1 = e_q0 + e_z0 * dt + 0.5 * a_first * dt * dt
    out[0] = eq1
    s = dt * np.arange(1, steps)
    ex = np.exp(-k * s)[:, None]
    s = s[:, None]
    # velocity error eps(s) = ez1 e + a_c (1-e)/K + a_d s e + a_r [(dt + s)/K - ...]
    int_free = ez1 * (1.0 - ex) / k
    int_const = a_const / k * (s - (1.0 - ex) / k)
    int_decay = a_decay * (1.0 - ex * (1.0 + k * s)) / (k * k)
    # a_r (dt + s) forcing from rest: eps = a_r[(dt+s)/K - 1/K^2 - (dt/K - 1/K^2) e^{-Ks}]
    c0 = dt / k - 1.0 / (k * k)
    int_rate = a_rate * ((dt * s + 0.5 * s * s) / k - s / (k * k) - c0 * (1.0 - ex) / k)
    if signed:
        out[1:] = eq1 + int_free + int_const + int_decay + int_rate
        return out
    out[1:] = eq1 + int_free + int_const + int_decay + np.maximum(int_rate, 0.0)
    return np.maximum.accumulate(out, axis=0)


HOLD_TUBE_SAMPLES = 20
"""Samples per control period on which :func:`hold_tube_profiles` takes its running maxima."""


def hold_decay_shapes(dt: float, steps: int, gain: float) -> np.ndarray:
    """Per period, the model's own acceleration under the sampled hold backup, per unit.

    The backup is computed at each sample and held for the period: per DOF the model's
    ``(e, zeta)`` at period starts obey ``e' = e + dt zeta + dt^2/2 c``,
    ``zeta' = zeta + dt c`` with ``c = -K_p e - K zeta`` (to first order). Row 0: ``|c|``
    in period s (s = 1 the first period of the backup) from ``(e_1, zeta_1) = (0, 1)``;
    row 1: from ``(1, 0)``. Shape (2, steps); column 0 (the candidate's period) is 0.
    """
    k, kp = float(gain), 0.25 * float(gain) ** 2
    out = np.zeros((2, steps))
    for row, state in enumerate(((0.0, 1.0), (1.0, 0.0))):
        e, z = state
        for s in range(1, steps):
            c = -kp * e - k * z
            out[row, s] = abs(c)
            e, z = e + dt * z + 0.5 * dt * dt * c, z + dt * c
    return out


def hold_tube_profiles(
    dt: float, steps: int, gain: float, samples: int = HOLD_TUBE_SAMPLES
) -> np.ndarray:
    r"""The error tube's unit responses under the sampled configuration-holding backup.

    The tube of :func:`error_tube` for the backup of :func:`hold_backup_input`, which
    (like the rollout) is computed at each control sample and held for the period. Per
    degree of freedom the plant's error from the model obeys, to first order,
    ``eps_ddot = a(t)`` in the first period (the candidate held, no feedback) and
    ``eps_ddot = c_k + a(t)``, ``c_k = -K_p eps(t_k) - K eps_dot(t_k)`` in period
    k >= 1 (``K_p = K^2/4``), with ``|a(t)| <= a_c + a_z S_z(t) + a_e S_e(t) + a_r (dt
    + s)`` after the first period (S_z, S_e: :func:`hold_decay_shapes`, the
    model's own acceleration, on which the mismatch acts; s the time since the first
    period). The sampled loop is not positive (its impulse response changes sign for
    large ``K dt``), so each bound is ``sum |g(t, tau)| b(tau)`` over the loop's impulse
    responses g, computed on ``samples`` points per period (the forcing bound taken at
    its largest over each point's interval), and replaced by its running maximum: row
    s bounds the response anywhere up to the end of period s (on that grid).

    Returns:
        Rows e_q0, e_z0, a_first, a_const, a_z, a_rate, a_e; shape (7, steps).
    """
    k, kp = float(gain), 0.25 * float(gain) ** 2
    n_fine, h = steps * samples, dt / samples

    def run(eps: float, vel: float, forcing: np.ndarray | None, start: int) -> np.ndarray:
        out = np.zeros(n_fine)
        c = 0.0
        for i in range(start, n_fine):
            if i % samples == 0:
                c = -kp * eps - k * vel
            acc = c + (0.0 if forcing is None else forcing[i])
            eps, vel = eps + h * vel + 0.5 * h * h * acc, vel + h * acc
            out[i] = eps
        return out

    # from the end of the first period: the free responses and the impulse responses
    # of one point at each offset inside a period (the loop is periodic in dt)
    free_e = np.abs(run(1.0, 0.0, None, samples))
    free_v = np.abs(run(0.0, 1.0, None, samples))
    unit = np.zeros(n_fine)
    impulse = np.empty((samples, n_fine))
    for o in range(samples):
        unit[:] = 0.0
        unit[samples + o] = 1.0
        impulse[o] = np.abs(run(0.0, 0.0, unit, samples + o))
    gmat = np.zeros((n_fine, n_fine))  # |g(t_i, tau_j)| for the closed-loop points j
    for j in range(samples, n_fine):
        o, shift = (j - samples) % samples, ((j - samples) // samples) * samples
        gmat[j:, j] = impulse[o, j - shift : n_fine - shift]
    fine = np.arange(n_fine)
    s_end = (fine - samples + 1) * h  # time since the first period at each point's end
    shapes = hold_decay_shapes(dt, steps, gain)
    period = fine // samples
    closed = fine >= samples
    bounds = {
        3: closed * 1.0,
        4: shapes[0, period] * closed,
        5: (dt + s_end) * closed,
        6: shapes[1, period] * closed,
    }
    t = (fine + 1) * h
    first = ~closed
    resp = np.empty((7, n_fine))
    resp[0] = np.where(first, 1.0, free_e)
    resp[1] = np.where(first, t, dt * free_e + free_v)
    resp[2] = np.where(first, 0.5 * t * t, 0.5 * dt * dt * free_e + dt * free_v)
    for row, b in bounds.items():
        resp[row] = gmat @ b
    resp = np.maximum.accumulate(resp, axis=1)
    return resp[:, samples - 1 :: samples].copy()


def hold_error_tube(
    dt: float,
    steps: int,
    gain: float,
    e_q0: np.ndarray,
    e_z0: np.ndarray,
    a_first: np.ndarray,
    a_const: np.ndarray,
    a_zeta: np.ndarray,
    a_rate: np.ndarray,
    a_hold: np.ndarray,
) -> np.ndarray:
    """:func:`error_tube` for the configuration-holding backup (bounds, all >= 0).

    The combination of :func:`hold_tube_profiles` (inputs in its row order: ``a_zeta``
    and ``a_hold`` scale :func:`hold_decay_shapes`' rows): a bound on the plant's
    configuration error around the rollout up to the end of each period.

    Returns:
        Shape (steps, 6+n); nondecreasing in time.
    """
    prof = hold_tube_profiles(dt, steps, gain)
    inputs = np.stack([e_q0, e_z0, a_first, a_const, a_zeta, a_rate, a_hold])
    return prof.T @ inputs


def barrier_lipschitz(plant: PlantSpec, safe_set: SafeSet, theta: np.ndarray, factor: float):
    """Per barrier, the weights ``w`` of ``|dh| <= w . |dq|`` for a configuration error dq.

    ``dq`` per generalised coordinate (base position [m], base attitude [rad], joints
    [rad]). Obstacle: ``|dp_e| <= ||dq_pos|| + r_0 ||dq_att|| + sum_j r_j |dq_j|`` with
    :math:`r_j` the longest distance from joint j (r_0: the base origin) to the end
    effector (the sum of the link lengths after it and the tool offset), valid in every
    configuration; obstacles take the sum of the three position and attitude entries
    (``||.||_2 <= ||.||_1``). Joint limits: 1 on their joint. Actuation index:
    ``factor * |d det G / d theta_j|`` at ``theta`` (first order).

    Returns:
        Shape (k + 1 + 2n, 6 + n).
    """
    pk = plant.params
    k = safe_set.kernel_args().as_tuple()[1].shape[0]
    w = _geometric_weights(plant, k)
    grad = act.actuation_index_gradient(pk, np.asarray(theta, dtype=np.float64))
    w[k, 6:] = factor * np.abs(grad)
    return w


def _geometric_weights(plant: PlantSpec, k: int) -> np.ndarray:
    """:func:`barrier_lipschitz` without the actuation index's row (zero there)."""
    pk = plant.params
    lengths = np.asarray(pk[packed.LENGTHS], dtype=np.float64)
    n = plant.n_joints
    # distance from the base origin / joint j to the tool, bounded by the links after
    # it and the tool offset (an over-bound wherever the frames sit on their links)
    after = np.cumsum(lengths[::-1])[::-1]  # after[j] = sum of lengths[j:]
    reach = np.array([after[min(j, after.shape[0] - 1)] for j in range(n + 1)])
    reach += plant.ee_offset
    w = np.zeros((k + 1 + 2 * n, 6 + n))
    w[:k, :3] = 1.0
    w[:k, 3:6] = reach[0]
    w[:k, 6:] = reach[1:]
    for j in range(n):
        w[k + 1 + j, 6 + j] = 1.0
        w[k + 1 + n + j, 6 + j] = 1.0
    return w


def hold_input(plant: PlantSpec, x: np.ndarray) -> tuple[np.ndarray, bool]:
    """The input that holds station at x in the plant's current, and whether one exists.

    The least-norm ``u`` with ``B u = n(x, 0)`` (rest relative to the ground); where it
    leaves the input box, the bounded least squares over the box (SciPy's
    ``lsq_linear``) decides: viable when its residual is below 1e-6 of the bias.

    Returns:
        ``(u, viable)``; u shape (m,) [N, N m].
    """
    b, bias, _ = hold_terms(np.asarray(x, dtype=np.float64), plant.params)
    return _hold_from(b, bias, plant.u_max)


def _hold_from(
    b: np.ndarray, bias: np.ndarray, u_max: float, u: np.ndarray | None = None
) -> tuple[np.ndarray, bool]:
    """:func:`hold_input` from ``B`` and ``n(x, 0)`` at x (and the least-norm u, if known)."""
    if u is None:
        u = np.linalg.lstsq(b, bias, rcond=None)[0]
    if np.max(np.abs(u)) <= u_max:
        return u, True
    res = lsq_linear(b, bias, bounds=(-u_max, u_max))
    miss = float(np.linalg.norm(b @ res.x - bias))
    return res.x, miss <= 1e-6 * max(float(np.linalg.norm(bias)), 1.0)


# ------------------------------------------------------------ certifier
class RobustCertifier(_CertifierBase):
    """Certify inputs with the station-keeping backup in the estimated current.

    Duck-types :class:`~aiauv_gym.wrappers.certificate.BackupCertifier` for
    :class:`~aiauv_gym.wrappers.SafetyFilter` (``certify``, ``brake``, ``continuation``,
    ``margins``, ``barrier_values``, ``share_prediction``, ``set_safe_set``,
    ``set_obstacles``); :meth:`observe` feeds the estimator, :meth:`info` reports.

    Args:
        env: The unwrapped AIAUV env (its plant spec, safe set, model, ocean).
        spec: The disturbance bounds.
        margins: Base margins by kind (as the still-water certifier's), under the tube.
        brake_rate: K [1/s] of the station-keeping backup.
        tail_factor: Safety factor of the tail bound.
        max_steps: Longest rollout [control periods].
    """

    _STATION = True  # the station-keeping backup (:func:`station_input`)
    compiled = True
    """Margins by the compiled kernels (:func:`_state_terms_kernel`, :func:`_tube_rows`);
    ``False``: the NumPy reference (:meth:`_state_terms_reference`, :meth:`tube`), the
    same equations, equal to rounding (``tests/test_robust_filter.py``)."""

    def __init__(
        self,
        env,
        spec: RobustSpec,
        margins: dict[str, float] | None,
        brake_rate: float,
        tail_factor: float,
        max_steps: int,
    ) -> None:
        from aiauv_gym.control.disturbance import DisturbanceObserver

        self.spec = spec
        self.nominal = env.plant_spec
        self.brake_rate = float(brake_rate)
        self.tail_factor = float(tail_factor)
        self.max_steps = int(max_steps)
        self.hold = bool(spec.hold_configuration)
        self.hold_gain = 0.25 * self.brake_rate**2 if self.hold else 0.0
        """K_p [1/s^2] of the configuration hold (critically damped at ``brake_rate``)."""
        self._margin_by_kind = {} if margins is None else dict(margins)
        kwargs = dict(DEFAULT_OBSERVER)
        kwargs.update({} if spec.observer is None else dict(spec.observer))
        self.observer = DisturbanceObserver(env.model, self.nominal.dt, **kwargs)
        self._env = env
        self._u_max, self._du_max = self.nominal.u_max, self.nominal.du_max
        pk = self.nominal.params  # the secants' model: its own current array, written by
        self._scratch_pk = (*pk[: packed.CURRENT], np.zeros(3), *pk[packed.CURRENT + 1 :])
        self._alloc_buffers(self.nominal.n_inputs, self.nominal.n_state)
        self.set_safe_set(env.safe_set)
        self.reset()

    # ------------------------------------------------------------ state
    def reset(self) -> None:
        """New episode: the estimator starts over (current 0, bound the spec's speed)."""
        self.observer.reset()
        self._set_current(np.zeros(3), self.spec.current_speed)
        self._hold_q: np.ndarray | None = None  # the configuration the applied backup holds
        self._brake: tuple | None = None  # (x, u, hold_q) of the last brake computed
        self._viable = True
        self._noise = self._noise_bound()
        self.exact_feedback = not (np.any(self._noise[0] > 0) or np.any(self._noise[1] > 0))
        """No sensor-noise bound: the state the filter acts on is the plant's own."""
        self._alt: tuple | None = None  # (x, u, hold point) of this step's alternative()

    def _noise_bound(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-DOF bounds on the sensed configuration and velocity error (e_q0, e_z0)."""
        n = self.nominal.n_joints
        std = self.spec.noise_std
        if std is None:
            ocean = self._env.ocean
            std = getattr(ocean, "_std", None)
            if std is None or self._env.ocean.feedback != "estimated":
                std = np.zeros(self.nominal.n_state)
        std = self.spec.noise_sigmas * np.asarray(std, dtype=np.float64)
        e_q = np.zeros(6 + n)
        e_q[:3] = std[:3]
        e_q[3:6] = 2.0 * np.max(std[3:7])  # a quaternion error of e is an angle of 2 e
        e_q[6:] = std[7 : 7 + n]
        return e_q, std[7 + n :].copy()

    def _set_current(self, v_hat: np.ndarray, bound: float) -> None:
        self.current = np.asarray(v_hat, dtype=np.float64).copy()
        self.current_bound = float(bound)
        self.plant = self.nominal.with_current(self.current)
        self._plant_args = self.plant.kernel_args()
        self._pk = self.plant.params

    def observe(
        self,
        x: np.ndarray,
        u: np.ndarray,
        x_next: np.ndarray,
        predicted: np.ndarray | None = None,
        certified: bool = True,
    ) -> None:
        """One control period of (feedback state, applied input, next feedback state).

        ``predicted``: this certifier's model state one period after x with u (the
        applied certificate's first period, ``Certificate.next_state``), if there is
        one: the estimator's own prediction at the same estimate, bit for bit
        (:meth:`DisturbanceObserver.update`); ``certified``: whether u was applied
        with a certificate. The hold point stays while the backup toward it is
        applied, certified or not; the backup from a fresh hold point
        (:meth:`alternative`), applied, makes x's configuration the hold point; any
        other input drops it (the next backup starts from a fresh one). Where the
        backup toward the kept point is not certified the filter certifies the fresh
        one too and, if neither is, applies the one whose rollout came closer to its
        margins, so an uncertified PD that overshoots under the input rate bound is
        let go once the fresh point does better (docs/safety.md, "The configuration
        hold"). With a sensor-noise bound (a sensed state, :attr:`exact_feedback`
        false) there are no alternatives and 0.4.0's rule holds: the point stays
        while its backup is applied certified or inside the input box, and a clipped
        backup applied uncertified drops it.
        """
        est = self.observer.update(x, u, x_next, predicted)
        if self.hold:
            last = self._brake
            keep = last is not None and _same_bits(last[0], x) and _same_bits(last[1], u)
            if not self.exact_feedback:
                keep = keep and (certified or last[3])
            self._hold_q = last[2] if keep else None
            alt = self._alt  # the fresh hold point's backup applied: its point
            if alt is not None and _same_bits(alt[0], x) and _same_bits(alt[1], u):
                self._hold_q = alt[2]
            self._brake, self._alt = None, None
        speed = float(np.linalg.norm(est.current))
        if speed > self.spec.current_speed:  # outside the class: keep the estimate, say so
            bound = est.current_bound
        else:  # |v_c| <= current_speed, so |v_c - v_hat| <= current_speed + |v_hat|
            bound = min(est.current_bound, self.spec.current_speed + speed)
        self._set_current(est.current, bound)

    def viability(self, x: np.ndarray) -> bool:
        """Whether an input in the box holds station at x in the estimated current."""
        x = np.asarray(x, dtype=np.float64)
        if self.compiled:  # B, n(x, 0), u_hold of the tube's terms (the next step's, cached)
            b, bias0, u_hold = self._terms_at(x)["hold"]
            _, ok = _hold_from(b, bias0, self.plant.u_max, u_hold)
        else:
            _, ok = hold_input(self.plant, x)
        self._viable = ok
        return ok

    # --------------------------------------------------------- the hold
    def brake(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The backup input at x after ``u_prev`` (inside the box).

        With :attr:`hold` the configuration-holding backup (:func:`hold_backup_input`)
        toward the hold point of the backup applied so far, or, where the last applied
        input was not the backup, toward x's own configuration; :meth:`certify` of
        this input rolls out with the same hold point, and once it is applied
        (:meth:`observe`) the hold point stays until another input is.
        """
        if not self.hold:
            return super().brake(x, u_prev)
        x = np.asarray(x, dtype=np.float64)
        hold_q = self._own_configuration(x) if self._hold_q is None else self._hold_q
        u, unclipped = self._hold_backup(x, u_prev, hold_q)
        self._brake = (x.copy(), u.copy(), hold_q, unclipped)
        return u

    def _own_configuration(self, x: np.ndarray) -> np.ndarray:
        """The configuration of x (shape (7+n,)): a fresh hold point at x."""
        return x[: 7 + self.nominal.n_joints].copy()

    def _hold_backup(
        self, x: np.ndarray, u_prev: np.ndarray, hold_q: np.ndarray
    ) -> tuple[np.ndarray, bool]:
        """:func:`hold_backup_input` toward ``hold_q`` in this step's model: (u, unclipped)."""
        u, unclipped, *_ = hold_backup_input(
            x,
            self._pk,
            self.brake_rate,
            self.hold_gain,
            hold_q,
            np.asarray(u_prev, dtype=np.float64),
            self._du_max,
            self._u_max,
        )
        return u, bool(unclipped)

    def alternative(self, x: np.ndarray, u_prev: np.ndarray) -> np.ndarray | None:
        """Another backup to certify where the backup toward the kept hold point fails.

        With a kept hold point (:attr:`hold_point`): the backup at x from a *fresh*
        one, x's own configuration (zero hold error: the velocity-only station keeping
        at this step; its rollout then holds the model's configuration after the
        first period, as every candidate's does). ``None`` otherwise, and with a
        sensor-noise bound (:attr:`exact_feedback` false): there the rollouts start
        from a sensed state, their margins ranked the two backups differently from
        step to step and the applied law alternated between them until the base rolled
        (measured: docs/safety.md, "The configuration hold"). The filter certifies
        it too; where neither is certified, it applies the one whose rollout came
        closer to its margins.
        """
        if not self.hold or self._hold_q is None or not self.exact_feedback:
            return None
        x = np.asarray(x, dtype=np.float64)
        fresh = self._own_configuration(x)
        u, _ = self._hold_backup(x, u_prev, fresh)
        self._alt = (x.copy(), u.copy(), fresh)
        return u

    @property
    def hold_point(self) -> np.ndarray | None:
        """The configuration the applied backup holds (shape (7+n,)), or ``None``."""
        return None if self._hold_q is None else self._hold_q.copy()

    def _hold_for(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The hold point of u's rollout: the brake's, if u is the brake at x, else fresh."""
        last = self._brake
        if last is not None and _same_bits(last[0], x) and _same_bits(last[1], u):
            return last[2]
        return None

    def _hold_start(self, x: np.ndarray, u0: np.ndarray, hold_q, terms) -> np.ndarray:
        """Per DOF, a bound on the model's hold error where the backup begins (after u0)."""
        n = self.nominal.n_joints
        nd = 6 + n
        if hold_q is None:
            return np.zeros(nd)
        e = np.empty(nd)
        hold_error(x, hold_q, e)
        dt = self.nominal.dt
        thrust = np.abs(terms["minv_b"] @ u0 - terms["hold_signed"])
        return np.abs(e) + np.abs(x[7 + n :]) * dt + 0.5 * thrust * dt * dt

    def info(self) -> dict[str, Any]:
        """What ``info["safety"]`` gains with ``robust=True``."""
        return {
            "current_estimate": self.current.copy(),
            "current_bound": self.current_bound,
            "viable": self._viable,
        }

    # --------------------------------------------------------- margins
    def set_safe_set(self, safe_set: SafeSet) -> None:
        """Certify against ``safe_set`` from now on (also its configuration-free weights)."""
        super().set_safe_set(safe_set)
        self._w_geom = _geometric_weights(self.nominal, self._set_args[1].shape[0])

    def _state_terms(self, x: np.ndarray) -> dict[str, Any]:
        """What the tube needs at x that does not depend on the candidate.

        :meth:`_state_terms_reference`'s terms, by :func:`_state_terms_kernel` unless
        :attr:`compiled` is ``False``.
        """
        if not self.compiled:
            return self._state_terms_reference(x)
        b, bias0, u_hold, minv_b, hold_signed, w, cur_rows, noise_obs = _state_terms_kernel(
            x,
            self._plant_args,
            self._scratch_pk,
            self.current,
            max(self.current_bound, 1e-6),
            float(self.spec.current_rate),
            float(self.spec.lipschitz_factor),
            float(self.nominal.ee_offset),
            self._set_args[1].shape[0],
            self._w_geom,
            self._profiles(),
            self._noise[0],
        )
        return {
            "minv_b": minv_b,
            "hold_signed": hold_signed,
            "lipschitz": w,
            "current_rows": cur_rows,
            "noise_obstacle": noise_obs,
            "hold": (b, bias0, u_hold),
        }

    def _state_terms_reference(self, x: np.ndarray) -> dict[str, Any]:
        """What the tube needs at x that does not depend on the candidate (NumPy).

        The current's part of the tube is computed here: per DOF (for the joint and
        actuation-index barriers) and, for the obstacles, as the end effector's own
        displacement: per axis j of the current error, the signed tube ``E_j(t)`` of
        the acceleration error :math:`A_j` mapped by the end-effector Jacobian, ``P_j(t) =
        J_p E_j(t)``; for any error of norm <= dv, ``||sum_j d_j P_j|| <=
        sqrt(sum_j ||P_j||^2)`` (the larger sign per axis).
        """
        n = self.nominal.n_joints
        dv = max(self.current_bound, 1e-6)
        xr = x.copy()
        xr[7 + n :] = 0.0
        b, bias0, m_mat = hold_terms(x, self._pk)
        minv = np.linalg.inv(m_mat)
        resp = self._current_response(xr, dv)  # (3, 2, 6+n) signed
        a_cur = np.sqrt((np.abs(resp).max(axis=1) ** 2).sum(axis=0))
        # the drift of the current: the secant slope at dv over-bounds the slope at
        # v_hat for the convex drag, times the rate
        a_rate = a_cur / dv * self.spec.current_rate
        prof = self._profiles()  # (6, steps): unit responses, the tube is linear in its inputs
        held = prof[2] + prof[3]  # a_first = a_const = a: the current's error, held
        jp = self._env.model.end_effector_jacobian(x[7 : 7 + n])[:3]
        # signed tubes E_j(t) = held(t) A_j, so ||J_p E_j(t)|| = |held(t)| ||J_p A_j||
        axis_norm = np.linalg.norm(resp @ jp.T, axis=2).max(axis=1)  # (3,)
        ee = np.abs(held) * math.sqrt(float(axis_norm @ axis_norm))
        cur = np.outer(held, a_cur) + np.outer(prof[5], a_rate)
        w = barrier_lipschitz(self.nominal, self.safe_set, x[7 : 7 + n], self.spec.lipschitz_factor)
        k = self._set_args[1].shape[0]
        # obstacles: the end effector's column norms at x (times the factor for the
        # configuration's change), where smaller than the geometric bound
        cols = self.spec.lipschitz_factor * np.linalg.norm(jp, axis=0)
        w[:k] = np.minimum(w[:k], cols[None, :])
        cur_rows = cur @ w.T
        cur_rows[:, :k] = np.maximum.accumulate(ee)[:, None]
        # the sensed configuration's error on the obstacles, by blocks (2-norms: tighter
        # than the weights' sum over the three axes of a block)
        e_q0 = self._noise[0]
        att = min(
            float(w[0, 3:6].max()), self.spec.lipschitz_factor * float(np.linalg.norm(jp[:, 3:6]))
        )
        noise_obs = (
            float(np.linalg.norm(e_q0[:3]))
            + att * float(np.linalg.norm(e_q0[3:6]))
            + float(w[0, 6:] @ e_q0[6:])
        )
        # the drift of the current on the obstacles: per DOF through the Lipschitz weights
        cur_rows[:, :k] += np.outer(prof[5], a_rate) @ w[:k].T
        return {
            "minv_b": minv @ b,
            "hold_signed": minv @ bias0,
            "lipschitz": w,
            "current_rows": cur_rows,
            "noise_obstacle": noise_obs,
            "hold": (b, bias0, None),
        }

    def _profiles(self) -> np.ndarray:
        """The tube's unit responses: :func:`error_tube` of a 1 in each input in turn.

        Rows: e_q0, e_z0, a_first, a_const, a_decay, a_rate. Shape (6, steps). The tube
        of any inputs is their combination (the inputs are bounds, >= 0, and every
        response is nondecreasing).
        """
        key = (self.nominal.dt, self._tube_steps(), self.brake_rate, self.hold)
        if getattr(self, "_profile_key", None) != key:
            if self.hold:
                self._profile = hold_tube_profiles(*key[:3])
            else:
                eye = np.eye(6)
                self._profile = error_tube(*key[:3], *eye, signed=True).T.copy()
            self._profile_key = key
        return self._profile

    def _tube_steps(self) -> int:
        return self.max_steps + int(math.ceil(self.spec.hold_time / self.nominal.dt - 1e-9))

    def _current_response(self, x: np.ndarray, dv: float) -> np.ndarray:
        """The acceleration errors [m/s^2, rad/s^2] of current errors ``+-dv`` per axis.

        The model's acceleration at x (zero input) at ``v_hat +- dv e_j`` minus at
        ``v_hat``, by its own one-period prediction (secants, so the quadratic drag's
        ``D dv^2`` is included). Shape (3, 2, 6+n): axis, sign (+, -), DOF.
        """
        n = self.nominal.n_joints
        dt = self.nominal.dt
        u = np.zeros(self.nominal.n_inputs)
        ref = predict(x, u, self._plant_args)[7 + n :]
        out = np.zeros((3, 2, 6 + n))
        for j in range(3):
            for i, sign in enumerate((1.0, -1.0)):
                d = np.zeros(3)
                d[j] = sign * dv
                z = predict(x, u, self.nominal.with_current(self.current + d).kernel_args())
                out[j, i] = (z[7 + n :] - ref) / dt
        return out

    def tube(
        self,
        x: np.ndarray,
        u0: np.ndarray,
        terms: dict | None = None,
        hold_q: np.ndarray | None = None,
    ) -> np.ndarray:
        """Per-period margins a rollout from x with first input u0 adds to the base.

        Rows ``0 .. max_steps - 1`` are the period ends, then as many rows again
        ``hold_time`` later (the terminal tube). Shape (2 max_steps, k + 1 + 2n):
        the current's part (:meth:`_state_terms`) plus the Lipschitz weights times the
        per-DOF tube of the rest, from the accelerations the model may miss:
        mismatch ``mu`` (``mu / (1 - mu)`` times the inertial, damping and thrust
        terms: in the first period ``|M^-1 B u0| + |M^-1 n(x, 0)|``, after it
        ``|M^-1 n(x, 0)|`` (holding) plus ``K |zeta_1|`` decaying at rate K) and the
        sensor-noise bound as the initial error. With :attr:`hold`, the backup's own
        acceleration bound includes its hold term (``K_p |e_1|``, e_1 the hold
        error where it begins: zero for a fresh hold point, else from ``hold_q``) and
        the mismatch on the holding force, ``mu |M^-1 n(x, 0)|``, acts as a persistent
        force (bounded under the hold, :func:`hold_tube_profiles`).
        """
        terms = self._state_terms(x) if terms is None else terms
        n = self.nominal.n_joints
        mu = self.spec.mismatch / (1.0 - self.spec.mismatch)
        dt = self.nominal.dt
        # the input's deviation from holding (the holding force itself is measured:
        # the estimate of the current is fit to it, its error is the current's part)
        thrust = np.abs(terms["minv_b"] @ u0 - terms["hold_signed"])
        zeta1 = np.abs(x[7 + n :]) + thrust * dt
        e_q0, e_z0 = self._noise
        steps = self._tube_steps()
        prof = self._profiles()
        other = np.outer(prof[0], e_q0) + np.outer(prof[1], e_z0) + np.outer(prof[2], mu * thrust)
        if self.hold:
            e1 = self._hold_start(x, u0, hold_q, terms)
            other += (
                np.outer(prof[4], 2.0 * mu * zeta1)
                + np.outer(prof[6], 2.0 * mu * e1)
                + np.outer(prof[3], mu * np.abs(terms["hold_signed"]))
            )
        else:
            other += np.outer(prof[4], 2.0 * mu * self.brake_rate * zeta1)
        rows = terms["current_rows"] + other @ terms["lipschitz"].T
        k = self._set_args[1].shape[0]
        if k:  # obstacles: the noise's part by blocks (:meth:`_state_terms`)
            w_obs = terms["lipschitz"][0]
            rows[:, :k] += (terms["noise_obstacle"] - float(w_obs @ e_q0)) * prof[0][:, None]
        late = steps - self.max_steps
        return np.concatenate([rows[: self.max_steps], rows[late:]])

    def certify(
        self, x: np.ndarray, u: np.ndarray, margins: np.ndarray | None = None
    ) -> Certificate:
        """Certify ``u`` at x with the station-keeping backup and the tube margins.

        ``margins`` (default :attr:`margins`) is the base under the tube; the
        candidate-free terms of the tube are computed once per state and estimate.
        """
        x = np.asarray(x, dtype=np.float64)
        u = np.array(u, dtype=np.float64)
        base = self._margins if margins is None else np.asarray(margins, dtype=np.float64)
        terms = self._terms_at(x)
        steps = self.max_steps
        hold_q = self._hold_for(x, u) if self.hold else None
        if not self.compiled:
            rows = base[None, :] + self.tube(x, u, terms, hold_q)
            return self.certify_rows(x, u, rows[:steps], rows[steps:], hold_q)
        nb = base.shape[0]
        if getattr(self, "_rows", np.empty((0, 0))).shape != (steps, nb):
            self._rows, self._terminal = np.empty((steps, nb)), np.empty((steps, nb))
        n = self.nominal.n_joints
        e_q0, e_z0 = self._noise
        _tube_rows(
            x[7 + n :],
            u,
            terms["minv_b"],
            terms["hold_signed"],
            terms["lipschitz"],
            terms["current_rows"],
            terms["noise_obstacle"],
            self._profiles(),
            e_q0,
            e_z0,
            self._hold_start(x, u, hold_q, terms),
            self._tube_settings(),
            np.ascontiguousarray(base, dtype=np.float64),
            self._rows,
            self._terminal,
        )
        return self.certify_rows(x, u, self._rows, self._terminal, hold_q)

    def _tube_settings(self) -> tuple:
        mu = self.spec.mismatch / (1.0 - self.spec.mismatch)
        k = self._set_args[1].shape[0]
        dt, gain, kp = float(self.nominal.dt), float(self.brake_rate), float(self.hold_gain)
        return (float(mu), dt, gain, int(k), kp)

    def _terms_at(self, x: np.ndarray) -> dict[str, Any]:
        """:meth:`_state_terms` at x, cached by the state, the estimate and the safe set."""
        key = (x.tobytes(), self.current.tobytes(), self.current_bound, id(self.safe_set))
        if getattr(self, "_terms_key", None) != key:
            self._terms = self._state_terms(x)
            self._terms_key = key
        return self._terms

    def certify_rows(
        self,
        x: np.ndarray,
        u: np.ndarray,
        rows: np.ndarray,
        terminal: np.ndarray | None = None,
        hold_q: np.ndarray | None = None,
    ) -> Certificate:
        """Certify ``u`` at x against explicit per-period margins (and terminal margins).

        With :attr:`hold` the backup holds ``hold_q``, or (``None``) the model's
        configuration after the first period.
        """
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        terminal = rows if terminal is None else np.ascontiguousarray(terminal, dtype=np.float64)
        if self.hold:
            n = self.nominal.n_joints
            fresh = hold_q is None
            code, lowest, steps = hold_rollout(
                np.asarray(x, dtype=np.float64),
                np.array(u, dtype=np.float64),
                self._plant_args,
                self._set_args,
                rows,
                terminal,
                (self.brake_rate, self.tail_factor, self.max_steps, self.hold_gain),
                np.zeros(7 + n) if fresh else np.asarray(hold_q, dtype=np.float64),
                fresh,
                self._plan,
                self._period_min,
                self._states,
            )
            return self._result(code, lowest, steps)
        code, lowest, steps = station_rollout(
            np.asarray(x, dtype=np.float64),
            np.array(u, dtype=np.float64),
            self._plant_args,
            self._set_args,
            rows,
            terminal,
            (self.brake_rate, self.tail_factor, self.max_steps),
            self._plan,
            self._period_min,
            self._states,
        )
        return self._result(code, lowest, steps)

    def continuation(self, x, u_prev, margins=None) -> None:
        """No plan continuation: the estimate changes between steps (always ``None``)."""
        return None

    def share_prediction(self, model, x, u, next_state) -> bool:
        """Never: the certificate's model (estimated current) is not the env's plant."""
        return False

    def certify_start(self, x: np.ndarray, u_prev: np.ndarray) -> Certificate:
        """Whether a start is certified for every current the spec allows.

        Before any measurement the estimate is 0 and its error bound the spec's
        ``current_speed``: the backup from x (after ``u_prev``) must keep the tube.
        """
        return self.certify(x, self.brake(x, u_prev))


__all__ = [
    "RobustCertifier",
    "RobustSpec",
    "barrier_lipschitz",
    "error_tube",
    "hold_backup_input",
    "hold_decay_shapes",
    "hold_error",
    "hold_error_tube",
    "hold_input",
    "hold_rollout",
    "hold_tube_profiles",
    "station_input",
    "station_rollout",
]
