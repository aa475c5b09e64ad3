r"""The safety filter's projection QP for a batch of vehicles, in three compiled calls.

:meth:`SafetyFilter._project <aiauv_gym.wrappers.SafetyFilter>` of one vehicle, for the
filter's default configuration (rate-aware rows, one level of hard rows, the DAQP
backend), is: the context at the state (:func:`~aiauv_gym.control.context.build_context`),
the rate-aware rows (:meth:`RateAwareECBF.stacked_rows`), the objective
:math:`(u - u_{rl})^\top W (u - u_{rl})`, the QP assembled as the hierarchy does
(:func:`~aiauv_gym.control.hierarchy._assemble_kernel`), one cold DAQP solve, the
answer's acceptance (:func:`~aiauv_gym.control.qp._scaled_violation`) and the clip into
the input box. :class:`~aiauv_gym.wrappers.VectorSafetyFilter` runs the same steps for
every vehicle that needs a projection:

1. :func:`projection_qp_data` (``prange`` over the vehicles, cached): context, rows,
   objective and box, written into one :class:`~aiauv_gym.control.daqp_c.Workspaces`
   slot per vehicle;
2. :func:`projection_solve` (``prange``, not cached: it calls DAQP's C API through
   ctypes pointers): a cold setup and solve per slot, what ``daqp.Model.setup`` +
   ``solve`` run;
3. :func:`projection_accept` (``prange``, cached): the acceptance and the clip.

The same compiled building blocks in the same order as the single filter, so the same
bits (``tests/test_vector_filter.py``). What the single filter would do with an answer
that is neither optimal and accepted nor infeasible (a Clarabel re-solve) is left to it:
such a vehicle, and one whose state or rows are not finite (an exception there), gets
:data:`CODE_PYTHON`, and the caller runs the single filter's own projection for it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from aiauv_gym.control.barriers.rate_aware import _stacked_rows_kernel
from aiauv_gym.control.context import _context_kernel
from aiauv_gym.control.daqp_c import DAQP_INF, EXIT_OPTIMAL, workspace_forget, workspace_solve
from aiauv_gym.control.hierarchy import _assemble_kernel
from aiauv_gym.control.qp import _scaled_violation
from aiauv_gym.envs._vector_kernels import _maximum, _minimum
from aiauv_gym.model.vecops import matvec

CODE_READY = 0
"""The QP data are written; the solve comes next."""
CODE_SOLVED = 1
"""Solved and accepted: the projection is in ``out``."""
CODE_HELD = 2
"""DAQP reports the QP infeasible: no projection (the single filter's ``None``)."""
CODE_PYTHON = 3
"""Anything else: the caller runs the single filter's projection for this vehicle."""

EXIT_INFEASIBLE = -1

_JIT = {"cache": True, "nogil": True, "parallel": True}


@njit(**_JIT)
def projection_qp_data(
    group,
    X,
    U_rl,
    U_prev,
    pk,
    offset,
    centers,
    clearances,
    sigma_min,
    limits,
    eps,
    dt,
    p1,
    p2,
    p3,
    W,
    m2W,
    u_max,
    du_max,
    margin,
    H,
    f,
    A,
    bupper,
    blower,
    lo_out,
    hi_out,
    code,
):  # pragma: no cover - compiled
    """Write the projection QP of each vehicle ``e`` of ``group`` into slot ``e``.

    Args (per vehicle e, shapes for N vehicles, m inputs, k rows, n joints): ``X`` (N,
    13 + 2n) states, ``U_rl`` (N, m) candidates, ``U_prev`` (N, m) held inputs, ``pk`` the
    packed model, ``offset`` the end-effector offset, ``centers`` (N, K, 3) and
    ``clearances`` (N, K) the rows' obstacles (tightening folded in), ``sigma_min`` and
    ``limits`` (n, 2) the actuation-index and joint-limit bounds, ``eps``, ``dt`` and the
    poles of the rate-aware rows, ``W`` (m, m) the weights and ``m2W = -2 W``,
    ``u_max`` / ``du_max`` the box, ``margin`` the hierarchy's box margin; the slot
    arrays ``H`` (N, m, m), ``f`` (N, m), ``A`` (N, k, m), ``bupper`` / ``blower``
    (N, m + k) and the box ``lo_out`` / ``hi_out`` (N, m); ``code`` (N,) is set to
    :data:`CODE_READY` or :data:`CODE_PYTHON`.
    """
    m = U_rl.shape[1]
    n = limits.shape[0]
    nc = 7 + n
    for j in prange(group.shape[0]):
        e = group[j]
        x = X[e].copy()
        finite = True
        for i in range(x.shape[0]):
            if not math.isfinite(x[i]):
                finite = False
        q = x[3:7]
        if not finite or math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) < 1e-6:
            code[e] = CODE_PYTHON  # check_state raises there
            continue
        _, _, _, drift, gain, _, _, _, ee_pos, ee_rot, jac_e, ee_bias = _context_kernel(
            x, pk, offset
        )
        zeta = np.ascontiguousarray(x[nc:])
        ee_twist = matvec(jac_e, zeta)
        u_prev = U_prev[e].copy()
        a, b = _stacked_rows_kernel(
            pk,
            offset,
            x,
            gain,
            drift,
            ee_pos,
            ee_rot,
            jac_e,
            ee_twist,
            ee_bias,
            u_prev,
            centers[e],
            clearances[e],
            sigma_min,
            limits,
            eps,
            dt,
            p1,
            p2,
            p3,
        )
        ok = True
        for r in range(b.shape[0]):
            if not math.isfinite(b[r]):
                ok = False
            for i in range(m):
                if not math.isfinite(a[r, i]):
                    ok = False
        if not ok:
            code[e] = CODE_PYTHON  # stacked_rows raises there
            continue
        c = matvec(m2W, U_rl[e].copy())
        lo = np.empty(m)
        hi = np.empty(m)
        for i in range(m):  # InputBox.bounds: np.minimum(np.maximum(...)), same order
            lo[i] = _minimum(_maximum(u_prev[i] - du_max, -u_max), u_max)
            hi[i] = _minimum(_maximum(u_prev[i] + du_max, -u_max), u_max)
        k = b.shape[0]
        P, qv, Aq, bq, lb, ub = _assemble_kernel(
            W,
            c,
            np.zeros((0, m)),
            np.zeros(0),
            np.zeros(0),
            a,
            b,
            np.full(k, np.nan),
            np.zeros(k, dtype=np.bool_),
            np.zeros((0, m)),
            np.zeros(0),
            lo,
            hi,
            margin,
        )
        H[e] = P
        f[e] = qv
        A[e] = Aq
        for i in range(m):  # _DaqpBackend._run: bounds first, then the rows
            bupper[e, i] = _minimum(ub[i], DAQP_INF)
            blower[e, i] = _maximum(lb[i], -DAQP_INF)
        for r in range(k):
            bupper[e, m + r] = bq[r]
            blower[e, m + r] = -DAQP_INF
        lo_out[e] = lo
        hi_out[e] = hi
        code[e] = CODE_READY


@njit(cache=False, nogil=True, parallel=True)
def projection_solve(
    group, code, ready, work, problem, result, x, lam, flags
):  # pragma: no cover - compiled
    """A cold DAQP setup and solve of every ready slot of ``group``.

    What ``daqp.Model.setup`` + ``solve`` run for the single filter, whose QP is reset
    before each projection.
    """
    for j in prange(group.shape[0]):
        e = group[j]
        if code[e] != CODE_READY:
            continue
        workspace_forget(e, ready)
        flag, _ = workspace_solve(e, ready, work, problem, result, x, lam)
        flags[e] = flag
        if ready[e] == 0:  # setup failed: the single filter's path reports it
            code[e] = CODE_PYTHON


@njit(**_JIT)
def projection_accept(
    group, code, flags, x, A, bupper, blower, lo, hi, tol, out
):  # pragma: no cover - compiled
    """The single filter's answer for each solved slot of ``group``.

    Accepted and clipped into ``out[e]`` (:data:`CODE_SOLVED`), infeasible
    (:data:`CODE_HELD`), or left to the single filter (:data:`CODE_PYTHON`).
    """
    m = out.shape[1]
    for j in prange(group.shape[0]):
        e = group[j]
        if code[e] != CODE_READY:
            continue
        if flags[e] == EXIT_INFEASIBLE:
            code[e] = CODE_HELD
            continue
        z = x[e]
        accepted = flags[e] == EXIT_OPTIMAL
        for i in range(m):
            if not math.isfinite(z[i]):
                accepted = False
        if accepted:
            b = np.ascontiguousarray(bupper[e, m:])
            lb = np.ascontiguousarray(blower[e, :m])
            ub = np.ascontiguousarray(bupper[e, :m])
            accepted = _scaled_violation(A[e], b, lb, ub, z) <= tol
        if not accepted:
            code[e] = CODE_PYTHON  # the single filter re-solves with Clarabel
            continue
        for i in range(m):  # the hierarchy's clip, then the filter's (the same box)
            u = _minimum(_maximum(z[i], lo[e, i]), hi[e, i])
            out[e, i] = _minimum(_maximum(u, lo[e, i]), hi[e, i])
        code[e] = CODE_SOLVED


__all__ = [
    "CODE_HELD",
    "CODE_PYTHON",
    "CODE_READY",
    "CODE_SOLVED",
    "projection_accept",
    "projection_qp_data",
    "projection_solve",
]
