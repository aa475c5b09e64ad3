r"""Equations of motion of the AIAUV, thesis Section 4.3 (numba-compiled kernels).

.. math::
    \dot\xi = J_\xi(q)\zeta, \qquad
    M(\theta)\dot\zeta + C(\theta,\zeta)\zeta + D(\theta,\zeta)\zeta + g(\xi)
    = B(\theta) u \quad (4.48)-(4.49)

with, summed over all L links,

.. math::
    M = \sum_i J_i^T M_i J_i, \quad
    C = \sum_i J_i^T M_i \dot J_i - J_i^T W_i J_i, \quad
    D = \sum_i J_i^T D_i J_i, \quad g = \sum_i J_i^T g_i

(4.56)-(4.65). The forward dynamics never forms M^-1 nor the C, D matrices: the
bias ``n = C zeta + D zeta + g`` is accumulated link by link from the twists
V_i = J_i zeta and c_i = dJ_i/dt zeta,

.. math::
    n = \sum_i J_i^T \big(M_i c_i - W_i V_i + D_i(V_i) V_i + g_i\big),
    \qquad -W_i V_i = \begin{bmatrix} \omega\times p \\ v\times p + \omega\times h
    \end{bmatrix}, \; (p, h) = M_i V_i,

summed without forming the J_i by the backward recursion F_n = w_n,
F_i = w_i + Ad^{-1}(A_i)^T F_{i+1} (joint j gets a_j . F_{j+1}, the base F_0; the
thrusters' wrenches join their links' w_i the same way, so B u - n is one pass).
M comes from the composite-rigid-body recursion (:func:`mass_matrix_crba_into`;
:func:`mass_matrix` keeps the sum over links), and M zeta_dot = B u - n is solved
by a Cholesky factorisation of the symmetric positive definite M.

The hot kernels (``*_ws``: :func:`assemble_ws`, :func:`factor_ws`,
:func:`accel_ws`, :func:`state_derivative_ws`) write into a workspace from
:func:`make_workspace` instead of allocating; the env's integrator and the safety
certificate step the model through the same ones, so they agree bit for bit.

**Ocean current.** A world-frame current velocity v_c (irrotational, constant over
a call) enters through the relative twist of every link,
V_r,i = V_i - V_c,i with V_c,i = (R_i^T v_c, 0): the rigid-body terms keep the
absolute twist, the added mass, its Kirchhoff (Coriolis) terms and the damping use
the relative one (Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control,
2011, Sec. 10.3),

.. math::
    M_{R,i}\dot V_i - W_{R,i}(V_i)V_i + M_{A,i}\dot V_{r,i} - W_{A,i}(V_{r,i})V_{r,i}
    + D_i(V_{r,i})V_{r,i} + g_i,
    \qquad \dot V_{c,i} = (v_{c,i}\times\omega_i, 0).

Summed, the link momentum is (p, h) = M_i V_i - M_A,i V_c,i and the Kirchhoff
terms become [omega x p; v x p - v_c x p_A + omega x h] with p_A the linear part of
M_A,i V_r,i. A constant current is a Galilean change of frame: the motion relative
to the water obeys the current-free equations exactly (tested). At zero current the
kernels take the current-free code path, so results are bit for bit those without
a current.

The parameters travel to the kernels as one tuple ``pk`` built by
:func:`pack_params`; the current is its last entry ``pk[CURRENT]``, a (3,) array
that :meth:`aiauv_gym.model.AIAUV.set_current` writes in place.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aiauv_gym.model import kinematics as kin
from aiauv_gym.model import packed
from aiauv_gym.model.params import VehicleParams

_JIT = {"cache": True, "nogil": True}
_INLINE = {"inline": "always", **_JIT}  # small helpers of hot loops: no call overhead

#: Gravity direction in the NWU world frame (z up).
GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])

ADDED_MASS = packed.ADDED_MASS
"""Index in ``pk`` of the per-link added-mass matrices M_A,i (L, 6, 6)."""
CURRENT = packed.CURRENT
"""Index in ``pk`` of the world-frame current velocity v_c [m/s] (3,)."""


def pack_params(params: VehicleParams) -> tuple:
    """Flatten :class:`VehicleParams` into the array tuple the kernels take.

    Returns ``(lengths, axes, Mi, d_lin, d_quad, f_coef, m_coef, thr_link, thr_wrench,
    M_A, current)``:
    per-link spatial inertia about the link origin (L, 6, 6), linear and quadratic
    damping (L, 6), restoring coefficients ``f_coef = (rho V - m) g`` (L,) and
    ``m_coef = rho V g r_b - m g r_g`` (L, 3) so that
    ``g_i = (f_coef gamma_i, m_coef x gamma_i)`` with gamma_i the gravity direction
    in link i (4.64)-(4.65), the thruster links (p,) and unit wrenches (p, 6)
    (scaled by the thruster gains), the added-mass part M_A,i of Mi (L, 6, 6) and the
    world-frame current velocity (3,), zero here.
    """
    n_links = params.n_links
    if params.restoring:
        buoy = params.rho * params.link_volumes * params.gravity
        weight = params.masses * params.gravity
        f_coef = buoy - weight
        m_coef = (
            buoy[:, None] * params.centres_of_buoyancy - weight[:, None] * params.centres_of_gravity
        )
    else:
        f_coef = np.zeros(n_links)
        m_coef = np.zeros((n_links, 3))
    return (
        np.ascontiguousarray(params.link_lengths, dtype=np.float64),
        np.ascontiguousarray(params.joint_axes, dtype=np.float64),
        np.ascontiguousarray(params.link_mass_matrices),
        np.ascontiguousarray(params.linear_damping),
        np.ascontiguousarray(params.quadratic_damping),
        np.ascontiguousarray(f_coef, dtype=np.float64),
        np.ascontiguousarray(m_coef, dtype=np.float64),
        np.ascontiguousarray(params.thruster_links, dtype=np.int64),
        np.ascontiguousarray(params.thruster_wrenches),
        np.ascontiguousarray(params.added_mass_matrices),
        np.zeros(3),
    )


@njit(**_JIT)
def mass_matrix(jac: np.ndarray, mi: np.ndarray) -> np.ndarray:
    """M = sum_i J_i^T M_i J_i (4.56), skipping the zero columns of each J_i."""
    nd = jac.shape[2]
    m = np.empty((nd, nd))
    mass_matrix_into(jac, mi, np.empty((6, nd)), m)
    return m


@njit(**_JIT)
def mass_matrix_into(jac: np.ndarray, mi: np.ndarray, tmp: np.ndarray, m: np.ndarray) -> None:
    """:func:`mass_matrix` written into ``m`` (nd, nd), with ``tmp`` (6, nd) as scratch."""
    n_links, _, nd = jac.shape
    m[:, :] = 0.0
    for i in range(n_links):
        k = min(6 + i, nd)
        for r in range(6):
            for c in range(k):
                acc = 0.0
                for s in range(6):
                    acc += mi[i, r, s] * jac[i, s, c]
                tmp[r, c] = acc
        for a in range(k):
            for b in range(a, k):
                acc = 0.0
                for s in range(6):
                    acc += jac[i, s, a] * tmp[s, b]
                m[a, b] += acc
    for a in range(nd):
        for b in range(a):
            m[a, b] = m[b, a]


@njit(**_JIT)
def _add_jt_wrench(jac_i: np.ndarray, wrench: np.ndarray, out: np.ndarray, k: int):
    """out[:k] += J_i[:, :k]^T wrench."""
    for c in range(k):
        acc = 0.0
        for s in range(6):
            acc += jac_i[s, c] * wrench[s]
        out[c] += acc


@njit(**_JIT)
def world_vector_in_links(rel_rots: np.ndarray, quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A world-frame vector in every link frame, R_{n,i}^T R_b^T v. Shape (L, 3)."""
    out = np.empty((rel_rots.shape[0], 3))
    world_vector_in_links_into(rel_rots, quat, v, np.empty((3, 3)), out)
    return out


@njit(**_JIT)
def world_vector_in_links_into(
    rel_rots: np.ndarray, quat: np.ndarray, v: np.ndarray, rb: np.ndarray, out: np.ndarray
) -> None:
    """:func:`world_vector_in_links` into ``out`` (L, 3), ``rb`` (3, 3) as scratch."""
    kin.quat_to_rot_into(quat, rb)
    vb0 = rb[0, 0] * v[0] + rb[1, 0] * v[1] + rb[2, 0] * v[2]
    vb1 = rb[0, 1] * v[0] + rb[1, 1] * v[1] + rb[2, 1] * v[2]
    vb2 = rb[0, 2] * v[0] + rb[1, 2] * v[1] + rb[2, 2] * v[2]
    n_links = rel_rots.shape[0]
    for i in range(n_links):
        for r in range(3):
            out[i, r] = rel_rots[i, 0, r] * vb0 + rel_rots[i, 1, r] * vb1 + rel_rots[i, 2, r] * vb2


@njit(**_JIT)
def gravity_in_links(rel_rots: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Gravity direction gamma_i = R_{n,i}^T gamma_0 in every link frame. Shape (L, 3)."""
    return world_vector_in_links(rel_rots, quat, GRAVITY_DIRECTION)


@njit(**_JIT)
def restoring_wrench(f_coef: float, m_coef: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """g_i = G_i gamma_i (4.64)-(4.65) in the link frame. Shape (6,)."""
    out = np.empty(6)
    out[0] = f_coef * gamma[0]
    out[1] = f_coef * gamma[1]
    out[2] = f_coef * gamma[2]
    out[3] = m_coef[1] * gamma[2] - m_coef[2] * gamma[1]
    out[4] = m_coef[2] * gamma[0] - m_coef[0] * gamma[2]
    out[5] = m_coef[0] * gamma[1] - m_coef[1] * gamma[0]
    return out


@njit(**_INLINE)
def _add_restoring_wrench(
    f_coef: float, m_coef: np.ndarray, gamma: np.ndarray, out: np.ndarray
) -> None:
    """Add :func:`restoring_wrench` to ``out`` (no allocation, same arithmetic)."""
    out[0] += f_coef * gamma[0]
    out[1] += f_coef * gamma[1]
    out[2] += f_coef * gamma[2]
    out[3] += m_coef[1] * gamma[2] - m_coef[2] * gamma[1]
    out[4] += m_coef[2] * gamma[0] - m_coef[0] * gamma[2]
    out[5] += m_coef[0] * gamma[1] - m_coef[1] * gamma[0]


@njit(**_JIT)
def link_bias_wrench(
    mi: np.ndarray, dlin: np.ndarray, dquad: np.ndarray, twist: np.ndarray, acc: np.ndarray
) -> np.ndarray:
    """M_i c_i - W_i V_i + D_i(V_i) V_i for one link (4.60)-(4.62). Shape (6,)."""
    out = np.empty(6)
    link_bias_wrench_into(mi, dlin, dquad, twist, acc, np.empty(6), out)
    return out


@njit(**_INLINE)
def link_bias_wrench_into(
    mi: np.ndarray,
    dlin: np.ndarray,
    dquad: np.ndarray,
    twist: np.ndarray,
    acc: np.ndarray,
    mom: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`link_bias_wrench` into ``out`` (6,), ``mom`` (6,) as scratch."""
    for r in range(6):  # explicit loops: numba's matmul calls BLAS, slow at 6 x 6
        m_acc = 0.0
        o_acc = 0.0
        for c in range(6):
            m_acc += mi[r, c] * twist[c]
            o_acc += mi[r, c] * acc[c]
        mom[r] = m_acc
        out[r] = o_acc
    v0, v1, v2, w0, w1, w2 = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    p0, p1, p2, h0, h1, h2 = mom[0], mom[1], mom[2], mom[3], mom[4], mom[5]
    out[0] += w1 * p2 - w2 * p1
    out[1] += w2 * p0 - w0 * p2
    out[2] += w0 * p1 - w1 * p0
    out[3] += v1 * p2 - v2 * p1 + w1 * h2 - w2 * h1
    out[4] += v2 * p0 - v0 * p2 + w2 * h0 - w0 * h2
    out[5] += v0 * p1 - v1 * p0 + w0 * h1 - w1 * h0
    for r in range(6):
        out[r] += (dlin[r] + dquad[r] * abs(twist[r])) * twist[r]


@njit(**_JIT)
def current_in_links(rel_rots: np.ndarray, quat: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Current velocity v_c,i = R_{n,i}^T v_c in every link frame [m/s]. Shape (L, 3)."""
    return world_vector_in_links(rel_rots, quat, current)


@njit(**_JIT)
def link_bias_wrench_current(
    mi: np.ndarray,
    ma: np.ndarray,
    dlin: np.ndarray,
    dquad: np.ndarray,
    twist: np.ndarray,
    acc: np.ndarray,
    vc: np.ndarray,
) -> np.ndarray:
    """:func:`link_bias_wrench` in a current ``vc`` (link frame, [m/s]). Shape (6,).

    Rigid-body terms in the absolute twist V, added mass, its Kirchhoff terms and the
    damping in the relative twist V_r = V - (vc, 0); includes -M_A dV_c/dt with
    dV_c/dt = (vc x omega, 0) (irrotational current, constant in the world frame).
    """
    out = np.empty(6)
    link_bias_wrench_current_into(mi, ma, dlin, dquad, twist, acc, vc, np.empty(6), out)
    return out


@njit(**_INLINE)
def link_bias_wrench_current_into(
    mi: np.ndarray,
    ma: np.ndarray,
    dlin: np.ndarray,
    dquad: np.ndarray,
    twist: np.ndarray,
    acc: np.ndarray,
    vc: np.ndarray,
    mom: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`link_bias_wrench_current` into ``out`` (6,), ``mom`` (6,) as scratch."""
    v0, v1, v2, w0, w1, w2 = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    c0, c1, c2 = vc[0], vc[1], vc[2]
    # dV_c/dt in the link frame: d(R^T v_c)/dt = -omega x (R^T v_c) = vc x omega
    dc0 = c1 * w2 - c2 * w1
    dc1 = c2 * w0 - c0 * w2
    dc2 = c0 * w1 - c1 * w0
    r0, r1, r2 = v0 - c0, v1 - c1, v2 - c2  # relative linear velocity
    for r in range(6):
        m_acc = 0.0
        o_acc = 0.0
        for c in range(6):
            m_acc += mi[r, c] * twist[c]
            o_acc += mi[r, c] * acc[c]
        mom[r] = m_acc - (ma[r, 0] * c0 + ma[r, 1] * c1 + ma[r, 2] * c2)  # M_R V + M_A V_r
        out[r] = o_acc - (ma[r, 0] * dc0 + ma[r, 1] * dc1 + ma[r, 2] * dc2)
    # linear part of M_A V_r
    pa0 = ma[0, 0] * r0 + ma[0, 1] * r1 + ma[0, 2] * r2
    pa1 = ma[1, 0] * r0 + ma[1, 1] * r1 + ma[1, 2] * r2
    pa2 = ma[2, 0] * r0 + ma[2, 1] * r1 + ma[2, 2] * r2
    pa0 += ma[0, 3] * w0 + ma[0, 4] * w1 + ma[0, 5] * w2
    pa1 += ma[1, 3] * w0 + ma[1, 4] * w1 + ma[1, 5] * w2
    pa2 += ma[2, 3] * w0 + ma[2, 4] * w1 + ma[2, 5] * w2
    p0, p1, p2, h0, h1, h2 = mom[0], mom[1], mom[2], mom[3], mom[4], mom[5]
    out[0] += w1 * p2 - w2 * p1
    out[1] += w2 * p0 - w0 * p2
    out[2] += w0 * p1 - w1 * p0
    out[3] += v1 * p2 - v2 * p1 + w1 * h2 - w2 * h1 - (c1 * pa2 - c2 * pa1)
    out[4] += v2 * p0 - v0 * p2 + w2 * h0 - w0 * h2 - (c2 * pa0 - c0 * pa2)
    out[5] += v0 * p1 - v1 * p0 + w0 * h1 - w1 * h0 - (c0 * pa1 - c1 * pa0)
    out[0] += (dlin[0] + dquad[0] * abs(r0)) * r0
    out[1] += (dlin[1] + dquad[1] * abs(r1)) * r1
    out[2] += (dlin[2] + dquad[2] * abs(r2)) * r2
    for r in range(3, 6):
        out[r] += (dlin[r] + dquad[r] * abs(twist[r])) * twist[r]


@njit(**_JIT)
def _unit_quat(q: np.ndarray) -> np.ndarray:
    return q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])


# ------------------------------------------------------------------------ workspace
# The allocation-free kernels (``*_ws``) take a workspace tuple of scratch arrays
# from :func:`make_workspace`; the env's integrator and the safety certificate both
# step the model through them, so the two agree bit for bit. Entries:
WS_ROTS = 0  # joint rotations (n, 3, 3)
WS_JAC = 1  # link body Jacobians (L, 6, 6+n) (jacobians_ws); J_0 = [I 0], zeros stay
WS_TWIST = 2  # link twists (L, 6)
WS_ACC = 3  # velocity-product accelerations dJ_i/dt zeta (L, 6)
WS_REL = 4  # spare (L, 3, 3)
WS_GAMMA = 5  # gravity direction in every link (L, 3)
WS_VC = 6  # current velocity in every link (L, 3)
WS_VEC6 = 7  # two 6-vector scratch rows (momentum, wrench)
WS_M = 8  # mass matrix (6+n, 6+n)
WS_TMP = 9  # net link wrenches (L, 6)
WS_LOW = 10  # lower Cholesky factor of M (6+n, 6+n)
WS_VECS = 11  # rows: spare, spare, rhs, spare (4, 6+n)
WS_QUAT = 12  # unit base quaternion (4,)
WS_ROT3 = 13  # 3 x 3 scratch
WS_STAGES = 14  # integrator stages k1..k4 and the stage state (5, 13+2n)
WS_POSES = 15  # link poses (L, 4, 4), last rows (0, 0, 0, 1)
WS_B = 16  # actuator matrix (6+n, p+n), joint columns (0; I)
WS_FLAGS = 17  # [Cholesky of M succeeded]
WS_WRENCH = 18  # link bias wrenches w_i = M_i c_i - W_i V_i + D_i V_i + g_i (L, 6)
WS_IC = 19  # composite inertias (L, 6, 6)
WS_Y = 20  # 6 x 6 scratch
WS_F = 21  # three 6-vector scratch rows


@njit(**_JIT)
def make_workspace(pk: tuple):
    """Scratch arrays for the allocation-free ``*_ws`` kernels of one vehicle (``pk``)."""
    n = pk[packed.AXES].shape[0]
    p = pk[packed.THRUSTER_LINKS].shape[0]
    nd = 6 + n
    n_links = n + 1
    jac = np.zeros((n_links, 6, nd))
    for r in range(6):
        jac[0, r, r] = 1.0
    poses = np.zeros((n_links, 4, 4))
    for i in range(n_links):
        poses[i, 3, 3] = 1.0
    bmat = np.zeros((nd, p + n))
    for j in range(n):
        bmat[6 + j, p + j] = 1.0
    return (
        np.empty((n, 3, 3)),
        jac,
        np.empty((n_links, 6)),
        np.empty((n_links, 6)),
        np.empty((n_links, 3, 3)),
        np.empty((n_links, 3)),
        np.empty((n_links, 3)),
        np.empty((2, 6)),
        np.empty((nd, nd)),
        np.empty((n_links, 6)),
        np.zeros((nd, nd)),
        np.empty((4, nd)),
        np.empty(4),
        np.empty((3, 3)),
        np.empty((5, 7 + n + nd)),
        poses,
        bmat,
        np.zeros(1, dtype=np.int64),
        np.empty((n_links, 6)),
        np.empty((n_links, 6, 6)),
        np.empty((6, 6)),
        np.empty((3, 6)),
    )


@njit(**_INLINE)
def _xt_apply(rot: np.ndarray, length: float, f: np.ndarray, out: np.ndarray) -> None:
    """Write Ad^-1(A)^T f into out: a wrench in frame i+1 in frame i (A = (rot, l e_x)).

    The dual of :func:`aiauv_gym.model.kinematics._adinv_apply`:
    ``(R f, R tau + p x R f)`` with p = (l, 0, 0). ``out`` must not alias ``f``.
    """
    f0, f1, f2, t0, t1, t2 = f[0], f[1], f[2], f[3], f[4], f[5]
    g0 = rot[0, 0] * f0 + rot[0, 1] * f1 + rot[0, 2] * f2
    g1 = rot[1, 0] * f0 + rot[1, 1] * f1 + rot[1, 2] * f2
    g2 = rot[2, 0] * f0 + rot[2, 1] * f1 + rot[2, 2] * f2
    out[0] = g0
    out[1] = g1
    out[2] = g2
    out[3] = rot[0, 0] * t0 + rot[0, 1] * t1 + rot[0, 2] * t2
    out[4] = rot[1, 0] * t0 + rot[1, 1] * t1 + rot[1, 2] * t2 - length * g2
    out[5] = rot[2, 0] * t0 + rot[2, 1] * t1 + rot[2, 2] * t2 + length * g1


@njit(**_JIT)
def mass_matrix_crba_into(
    lengths: np.ndarray,
    axes: np.ndarray,
    rots: np.ndarray,
    mi: np.ndarray,
    ic: np.ndarray,
    y: np.ndarray,
    vec: np.ndarray,
    m: np.ndarray,
) -> None:
    r"""M by the composite-rigid-body recursion (same M as :func:`mass_matrix`).

    Composite inertias :math:`I^c_n = M_n`, :math:`I^c_i = M_i + X_i^T I^c_{i+1} X_i`
    with :math:`X_i = \mathrm{Ad}^{-1}(A_i)`; then :math:`M_{00} = I^c_0`, and the
    column of joint j is :math:`F = I^c_{j+1} a_j` carried down the chain by
    :math:`X^T`: :math:`M_{6+l, 6+j} = a_l \cdot F_{l+1}`, :math:`M_{0:6, 6+j} = F_0`.
    ``ic`` (L, 6, 6), ``y`` (6, 6) and ``vec`` (3, 6) are scratch.
    """
    n = axes.shape[0]
    for r in range(6):
        for c in range(6):
            ic[n, r, c] = mi[n, r, c]
    tmp = vec[2]
    for i in range(n - 1, -1, -1):
        rot, length = rots[i], lengths[i]
        cmp_next = ic[i + 1]
        for c in range(6):  # Y = X^T C, column by column (C symmetric: its rows)
            _xt_apply(rot, length, cmp_next[c], tmp)
            for r in range(6):
                y[r, c] = tmp[r]
        for r in range(6):  # row r of X^T C X = Y X is X^T (row r of Y)
            _xt_apply(rot, length, y[r], tmp)
            for c in range(r, 6):
                ic[i, r, c] = mi[i, r, c] + tmp[c]
        for r in range(6):
            for c in range(r):
                ic[i, r, c] = ic[i, c, r]
    for r in range(6):
        for c in range(6):
            m[r, c] = ic[0, r, c]
    f, g = vec[0], vec[1]
    for j in range(n):
        ax0, ax1, ax2 = axes[j, 0], axes[j, 1], axes[j, 2]
        cmp_j = ic[j + 1]
        for r in range(6):
            f[r] = cmp_j[r, 3] * ax0 + cmp_j[r, 4] * ax1 + cmp_j[r, 5] * ax2
        m[6 + j, 6 + j] = ax0 * f[3] + ax1 * f[4] + ax2 * f[5]
        for l in range(j - 1, -1, -1):
            _xt_apply(rots[l + 1], lengths[l + 1], f, g)
            f, g = g, f
            v = axes[l, 0] * f[3] + axes[l, 1] * f[4] + axes[l, 2] * f[5]
            m[6 + l, 6 + j] = v
            m[6 + j, 6 + l] = v
        _xt_apply(rots[0], lengths[0], f, g)
        f, g = g, f
        for r in range(6):
            m[r, 6 + j] = f[r]
            m[6 + j, r] = f[r]


@njit(**_INLINE)
def _chain_sum(
    lengths: np.ndarray, axes: np.ndarray, rots: np.ndarray, w: np.ndarray, vec: np.ndarray, out
) -> None:
    """Write sum_i J_i^T w_i for link wrenches w (L, 6) into out (backward recursion).

    F_n = w_n, F_i = w_i + X_i^T F_{i+1}; out[6+j] = a_j . F_{j+1}, out[:6] = F_0.
    ``vec`` (3, 6) is scratch.
    """
    n = axes.shape[0]
    f, g = vec[0], vec[1]
    for r in range(6):
        f[r] = w[n, r]
    for i in range(n - 1, -1, -1):
        out[6 + i] = axes[i, 0] * f[3] + axes[i, 1] * f[4] + axes[i, 2] * f[5]
        _xt_apply(rots[i], lengths[i], f, g)
        for r in range(6):
            f[r] = w[i, r] + g[r]
    for r in range(6):
        out[r] = f[r]


@njit(**_INLINE)
def _world_vector_down_chain(
    rots: np.ndarray, rb: np.ndarray, v: np.ndarray, out: np.ndarray
) -> None:
    """A world vector in every link frame (L, 3): v_0 = R_b^T v, v_{i+1} = R_i^T v_i."""
    for r in range(3):
        out[0, r] = rb[0, r] * v[0] + rb[1, r] * v[1] + rb[2, r] * v[2]
    for i in range(rots.shape[0]):
        rot = rots[i]
        a0, a1, a2 = out[i, 0], out[i, 1], out[i, 2]
        for r in range(3):
            out[i + 1, r] = rot[0, r] * a0 + rot[1, r] * a1 + rot[2, r] * a2


@njit(**_JIT)
def assemble_ws(x: np.ndarray, pk: tuple, ws: tuple) -> None:
    """Rotations, twists, link bias wrenches and M at state x, into the workspace.

    M by :func:`mass_matrix_crba_into`; the link wrenches w_i (``ws[WS_WRENCH]``) sum to
    the bias ``sum_i J_i^T w_i`` in :func:`accel_ws` / :func:`bias_ws`. The Jacobians
    are not needed here (:func:`jacobians_ws`). In a current (``pk[CURRENT]``
    non-zero) with relative velocities (module doc); at zero current the still-water
    arithmetic.
    """
    rots, twist, acc, gam, vc = ws[0], ws[2], ws[3], ws[5], ws[6]
    mom = ws[WS_VEC6][0]
    wr, quat, r3 = ws[WS_WRENCH], ws[WS_QUAT], ws[WS_ROT3]
    lengths, axes, mi, dlin, dquad, f_coef, m_coef = (
        pk[packed.LENGTHS],
        pk[packed.AXES],
        pk[packed.LINK_INERTIA],
        pk[packed.LINEAR_DAMPING],
        pk[packed.QUADRATIC_DAMPING],
        pk[packed.RESTORING_FORCE],
        pk[packed.RESTORING_MOMENT],
    )
    n = axes.shape[0]
    norm = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for r in range(4):
        quat[r] = x[3 + r] / norm
    theta = x[7 : 7 + n]
    zeta = x[7 + n :]
    kin.joint_rotations_into(axes, theta, rots)
    kin.link_twists_into(lengths, axes, rots, zeta, twist, acc)
    kin.quat_to_rot_into(quat, r3)
    _world_vector_down_chain(rots, r3, GRAVITY_DIRECTION, gam)
    cur = pk[CURRENT]
    if cur[0] != 0.0 or cur[1] != 0.0 or cur[2] != 0.0:
        _world_vector_down_chain(rots, r3, cur, vc)
        ma = pk[ADDED_MASS]
        for i in range(n + 1):
            link_bias_wrench_current_into(
                mi[i], ma[i], dlin[i], dquad[i], twist[i], acc[i], vc[i], mom, wr[i]
            )
            _add_restoring_wrench(f_coef[i], m_coef[i], gam[i], wr[i])
    else:
        for i in range(n + 1):
            link_bias_wrench_into(mi[i], dlin[i], dquad[i], twist[i], acc[i], mom, wr[i])
            _add_restoring_wrench(f_coef[i], m_coef[i], gam[i], wr[i])
    mass_matrix_crba_into(lengths, axes, rots, mi, ws[WS_IC], ws[WS_Y], ws[WS_F], ws[WS_M])


@njit(**_INLINE)
def jacobians_ws(pk: tuple, ws: tuple) -> None:
    """The link Jacobians into ``ws[WS_JAC]`` from the rotations :func:`assemble_ws` left."""
    kin.link_jacobians_into(pk[packed.LENGTHS], pk[packed.AXES], ws[WS_ROTS], ws[WS_JAC])


@njit(**_JIT)
def bias_ws(pk: tuple, ws: tuple, out: np.ndarray) -> None:
    """The bias C zeta + D zeta + g = sum_i J_i^T w_i into ``out`` (after assemble_ws)."""
    _chain_sum(pk[packed.LENGTHS], pk[packed.AXES], ws[WS_ROTS], ws[WS_WRENCH], ws[WS_F], out)


@njit(**_INLINE)
def cholesky_into(a: np.ndarray, low: np.ndarray) -> bool:
    """Lower Cholesky factor of a symmetric a into low's lower triangle; False if a is not PD.

    A NaN pivot counts as a failure.
    """
    nd = a.shape[0]
    for j in range(nd):
        s = a[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, nd):
            s = a[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / d
    return True


@njit(**_INLINE)
def cho_solve_into(low: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> None:
    """Solve L L^T out = rhs (forward, then back substitution); out must not alias rhs."""
    nd = rhs.shape[0]
    for i in range(nd):
        s = rhs[i]
        for k in range(i):
            s -= low[i, k] * out[k]
        out[i] = s / low[i, i]
    for i in range(nd - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, nd):
            s -= low[k, i] * out[k]
        out[i] = s / low[i, i]


@njit(**_INLINE)
def factor_ws(ws: tuple) -> bool:
    """Cholesky-factor the workspace's M (after :func:`assemble_ws`); record success."""
    ok = cholesky_into(ws[WS_M], ws[WS_LOW])
    ws[WS_FLAGS][0] = 1 if ok else 0
    return ok


@njit(**_JIT)
def accel_ws(x: np.ndarray, u: np.ndarray, pk: tuple, ws: tuple, out: np.ndarray) -> None:
    """x_dot at (x, u) into out, from the terms :func:`assemble_ws`/:func:`factor_ws` left.

    The workspace must hold the terms of this x. B u - bias is summed link by link
    (each thruster's wrench on its link, minus w_i) by the backward recursion of
    :func:`bias_ws`, and M zeta_dot = B u - bias solved with the Cholesky factor (LU if
    it failed, as for a non-finite state, which then raises).
    """
    n = pk[packed.AXES].shape[0]
    thr_link, thr_wrench = pk[packed.THRUSTER_LINKS], pk[packed.THRUSTER_WRENCHES]
    p = thr_link.shape[0]
    wr = ws[WS_WRENCH]
    ext = ws[WS_TMP]  # net link wrenches e_i - w_i (L, 6)
    rhs = ws[WS_VECS][2]
    for i in range(n + 1):
        for s in range(6):
            ext[i, s] = -wr[i, s]
    for j in range(p):
        link = thr_link[j]
        for s in range(6):
            ext[link, s] += thr_wrench[j, s] * u[j]
    _chain_sum(pk[packed.LENGTHS], pk[packed.AXES], ws[WS_ROTS], ext, ws[WS_F], rhs)
    for j in range(n):
        rhs[6 + j] += u[p + j]
    kinematic_rates_into(x, n, ws[WS_QUAT], ws[WS_ROT3], out)
    if ws[WS_FLAGS][0] == 1:
        cho_solve_into(ws[WS_LOW], rhs, out[7 + n :])
    else:
        out[7 + n :] = np.linalg.solve(ws[WS_M], rhs)


@njit(**_INLINE)
def state_derivative_ws(x: np.ndarray, u: np.ndarray, pk: tuple, ws: tuple, out: np.ndarray):
    """x_dot = f(x) + g(x) u into out, allocation-free (workspace ``ws``)."""
    assemble_ws(x, pk, ws)
    factor_ws(ws)
    accel_ws(x, u, pk, ws, out)


@njit(**_JIT)
def generalized_terms(x: np.ndarray, pk: tuple):
    """Mass matrix, bias and link quantities at state x.

    Returns ``(M, bias, jac, rots)`` with bias = C zeta + D zeta + g (Shape (6+n,)),
    the arithmetic of :func:`assemble_ws` (relative velocities in a current).
    """
    ws = make_workspace(pk)
    assemble_ws(x, pk, ws)
    jacobians_ws(pk, ws)
    bias = np.empty(6 + pk[packed.AXES].shape[0])
    bias_ws(pk, ws, bias)
    return ws[WS_M], bias, ws[WS_JAC], ws[WS_ROTS]


@njit(**_JIT)
def actuator_matrix(jac: np.ndarray, thr_link: np.ndarray, thr_wrench: np.ndarray) -> np.ndarray:
    """B(theta) = [J_k^T B_k ... , (0; I_n)] of (4.53)-(4.55). Shape (6+n, p+n)."""
    nd = jac.shape[2]
    n = nd - 6
    p = thr_link.shape[0]
    b = np.zeros((nd, p + n))
    for j in range(n):
        b[6 + j, p + j] = 1.0
    actuator_matrix_into(jac, thr_link, thr_wrench, b)
    return b


@njit(**_JIT)
def actuator_matrix_into(
    jac: np.ndarray, thr_link: np.ndarray, thr_wrench: np.ndarray, b: np.ndarray
) -> None:
    """The thruster columns of B into ``b``, whose joint columns must already be (0; I)."""
    nd = jac.shape[2]
    p = thr_link.shape[0]
    for j in range(p):
        for r in range(nd):
            b[r, j] = 0.0
        link = thr_link[j]
        _add_jt_wrench(jac[link], thr_wrench[j], b[:, j], min(6 + link, nd))


@njit(**_JIT)
def input_force(
    jac: np.ndarray, thr_link: np.ndarray, thr_wrench: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """Tau = B(theta) u without forming B. Shape (6+n,)."""
    nd = jac.shape[2]
    n = nd - 6
    p = thr_link.shape[0]
    tau = np.zeros(nd)
    for j in range(p):
        link = thr_link[j]
        _add_jt_wrench(jac[link], thr_wrench[j] * u[j], tau, min(6 + link, nd))
    for j in range(n):
        tau[6 + j] += u[p + j]
    return tau


@njit(**_JIT)
def kinematic_rates(x: np.ndarray, n: int) -> np.ndarray:
    """xi_dot = J_xi(q) zeta (4.7)-(4.10). Shape (7+n,)."""
    out = np.empty(7 + n)
    kinematic_rates_into(x, n, np.empty(4), np.empty((3, 3)), out)
    return out


@njit(**_INLINE)
def kinematic_rates_into(
    x: np.ndarray, n: int, quat: np.ndarray, rot: np.ndarray, out: np.ndarray
) -> None:
    """:func:`kinematic_rates` into ``out[:7+n]``; ``quat`` (4,), ``rot`` (3, 3) scratch."""
    norm = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    for r in range(4):
        quat[r] = x[3 + r] / norm
    zeta = x[7 + n :]
    kin.quat_to_rot_into(quat, rot)
    for r in range(3):
        out[r] = rot[r, 0] * zeta[0] + rot[r, 1] * zeta[1] + rot[r, 2] * zeta[2]
    # T_q(q) = 0.5 [[-e1 -e2 -e3], [eta -e3 e2], [e3 eta -e1], [-e2 e1 eta]] (4.10)
    eta, e1, e2, e3 = 0.5 * quat[0], 0.5 * quat[1], 0.5 * quat[2], 0.5 * quat[3]
    w0, w1, w2 = zeta[3], zeta[4], zeta[5]
    out[3] = -e1 * w0 + -e2 * w1 + -e3 * w2
    out[4] = eta * w0 + -e3 * w1 + e2 * w2
    out[5] = e3 * w0 + eta * w1 + -e1 * w2
    out[6] = -e2 * w0 + e1 * w1 + eta * w2
    for j in range(n):
        out[7 + j] = zeta[6 + j]


@njit(**_JIT)
def state_derivative(x: np.ndarray, u: np.ndarray, pk: tuple) -> np.ndarray:
    """x_dot = f(x) + g(x) u (4.50)-(4.52), solved with M (Cholesky, no explicit inverse)."""
    out = np.empty(x.shape[0])
    state_derivative_ws(x, u, pk, make_workspace(pk), out)
    return out


@njit(**_JIT)
def coriolis_matrix(
    jac: np.ndarray, djac: np.ndarray, twist: np.ndarray, mi: np.ndarray
) -> np.ndarray:
    """C = sum_i J_i^T M_i dJ_i - J_i^T W_i J_i (4.60)-(4.61). Shape (6+n, 6+n)."""
    n_links, _, nd = jac.shape
    c = np.zeros((nd, nd))
    for i in range(n_links):
        mom = mi[i] @ twist[i]
        w = np.zeros((6, 6))
        sp = np.array([[0.0, -mom[2], mom[1]], [mom[2], 0.0, -mom[0]], [-mom[1], mom[0], 0.0]])
        sh = np.array([[0.0, -mom[5], mom[4]], [mom[5], 0.0, -mom[3]], [-mom[4], mom[3], 0.0]])
        w[:3, 3:] = sp
        w[3:, :3] = sp
        w[3:, 3:] = sh
        ji = np.ascontiguousarray(jac[i])
        c += ji.T @ (mi[i] @ np.ascontiguousarray(djac[i]) - w @ ji)
    return c


@njit(**_JIT)
def damping_matrix(
    jac: np.ndarray, twist: np.ndarray, dlin: np.ndarray, dquad: np.ndarray
) -> np.ndarray:
    """D = sum_i J_i^T D_i(V_i) J_i (4.62), D_i diagonal. Shape (6+n, 6+n)."""
    n_links, _, nd = jac.shape
    d = np.zeros((nd, nd))
    for i in range(n_links):
        ji = np.ascontiguousarray(jac[i])
        diag = dlin[i] + dquad[i] * np.abs(twist[i])
        d += ji.T @ (diag[:, None] * ji)
    return d


@njit(**_JIT)
def control_terms(x: np.ndarray, pk: tuple):
    """Everything :meth:`AIAUV.terms` returns, in one compiled pass.

    Returns ``(M, bias, B, zeta_drift, zeta_input, jac, poses)`` with
    ``[zeta_drift, zeta_input] = M^-1 [-bias, B]`` from one LU solve.
    """
    m, bias, jac, rots = generalized_terms(x, pk)
    b = actuator_matrix(jac, pk[packed.THRUSTER_LINKS], pk[packed.THRUSTER_WRENCHES])
    rhs = np.empty((b.shape[0], b.shape[1] + 1))
    rhs[:, 0] = -bias
    rhs[:, 1:] = b
    sol = np.linalg.solve(m, rhs)
    quat = _unit_quat(x[3:7])
    poses = kin.link_poses(pk[packed.LENGTHS], rots, x[:3].copy(), quat)
    return m, bias, b, sol[:, 0].copy(), sol[:, 1:].copy(), jac, poses
