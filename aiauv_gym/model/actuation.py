r"""Actuation index sigma_b = det(B B^T) and its exact joint-angle derivatives (thesis Sec. 5.2.2).

The actuation index (5.13) of the actuator configuration matrix B(theta) of
(4.53)-(4.55),

.. math:: \sigma_b(\theta) = \det G, \qquad G = B(\theta) B(\theta)^T,

vanishes where B loses rank (e.g. theta = 0 for the default vehicle: no roll
moment). A singularity-avoidance barrier sigma_b >= sigma_min needs its gradient
(task Jacobian (5.16)) and Hessian (the task Jacobian derivative (5.18)). The
thesis tabulates symbolic derivatives offline; here they are exact and analytic,
built from the geometry in the base frame.

Geometry (0-based: joint k joins link k and link k+1; thruster t on link L_t).
With R_{1,i} the rotation of link i relative to the base, O_k the origin of link
k+1 (where joint k sits) and lambda_k = R_{1,k} a_k the joint axis, thruster t's
column of B is

.. math::
    f_t = R_{1,L_t}\beta_t, \quad P_t = p_{1,L_t} + R_{1,L_t} r_t, \quad
    B_{:,t} = \begin{bmatrix} f_t \\ P_t\times f_t \\
    \lambda_k\cdot\big((P_t - O_k)\times f_t\big)\;(k < L_t)\end{bmatrix},

all in the base frame; the joint-torque columns are the constant (0; I_n). Only
the component of r_t normal to beta_t matters, so r_t is recovered from the
packed unit wrench (beta, r x beta) as beta x (r x beta).

Derivatives. Joint j rigidly rotates everything distal of it about lambda_j
through O_j: a point X on link L moves as dX/dtheta_j = lambda_j x (X - O_j) and
a vector V attached to link L as dV/dtheta_j = lambda_j x V (both for j < L,
else 0). Applying the rule twice (the proximal joint a <= b rotates the whole
first-derivative expression rigidly, Jacobi identity) gives

.. math::
    \frac{\partial^2 X}{\partial\theta_a\partial\theta_b} =
    \lambda_a\times\frac{\partial X}{\partial\theta_b}, \qquad a \le b < L,

and the same for vectors. The joint rows lambda_k . ((P - O_k) x f) are triple
products of quantities that all rotate together under joints j < k, so their
derivatives vanish unless every differentiating joint is >= k; the rest is the
product rule.

From dB_j, ddB_jl, with t_j = tr(G^-1 dG_j):

.. math::
    \frac{\partial\sigma}{\partial\theta_j} = \sigma t_j, \qquad
    \frac{\partial^2\sigma}{\partial\theta_j\partial\theta_l} = \sigma\big[
    t_j t_l - \mathrm{tr}(G^{-1} dG_l G^{-1} dG_j) + \mathrm{tr}(G^{-1} ddG_{jl})\big],

with dG_j = dB_j B^T + B dB_j^T and ddG_jl = ddB_jl B^T + dB_j dB_l^T + dB_l dB_j^T
+ B ddB_jl^T, evaluated through a Cholesky factorisation of G (never an explicit
inverse) and reduced to p x p products of the thruster columns.

Near-singular G. When Cholesky fails or sigma <= ``SINGULAR_RTOL`` * prod(diag G)
(Hadamard's bound: the ratio is invariant to row scaling of B, so a row of B that
merely becomes small, like the roll row near theta = 0, does not count; Cholesky
is accurate there), the formulas above divide by a vanishing eigenvalue of the
row-equilibrated G. There the gradient is taken through the adjugate,
grad_j = tr(adj(G) dG_j) with adj(G) = U diag(prod_{k != i} mu_k) U^T from the
symmetric eigen-decomposition G = U diag(mu) U^T (exact, no division), and the
Hessian by central differences of that gradient with step ``HESSIAN_FD_STEP``
(truncation error ~ h^2, about 1e-10 relative), symmetrised.

The kernels are numba-compiled and take the packed parameters ``pk`` of
:func:`aiauv_gym.model.dynamics.pack_params` (``AIAUV._pk``), so a controller can
call :func:`actuation_index_kernel` directly; :func:`actuation_index` and
:func:`actuator_matrix_derivatives` are the validated public wrappers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from aiauv_gym._validation import as_vector
from aiauv_gym.model import kinematics as kin
from aiauv_gym.model import packed
from aiauv_gym.model.vehicle import AIAUV

_JIT = {"cache": True, "nogil": True}

#: Relative singularity threshold: the adjugate / finite-difference path is used
#: when sigma <= SINGULAR_RTOL * prod(diag(G)).
SINGULAR_RTOL = 1e-12
#: Step [rad] of the central differences of the adjugate gradient (singular path).
HESSIAN_FD_STEP = 1e-5


class ActuationIndex(NamedTuple):
    """Actuation index sigma_b = det(B B^T) (5.13) with its joint-angle derivatives.

    Attributes:
        value: sigma_b (dimensionless here: thrust columns per N, joint columns identity).
        gradient: d sigma_b / d theta [1/rad]; the joint block of J_b (5.16). Shape (n,).
        hessian: d^2 sigma_b / d theta^2 [1/rad^2], symmetric; J_b_dot's joint block is
            theta_dot^T hessian (5.18). Shape (n, n).
    """

    value: float
    gradient: np.ndarray
    hessian: np.ndarray


class ActuatorMatrixDerivatives(NamedTuple):
    """B(theta) and its first and second joint-angle derivatives.

    Attributes:
        B: Actuator configuration matrix (4.53)-(4.55). Shape (6+n, p+n).
        dB: dB[j] = dB / d theta_j. Shape (n, 6+n, p+n).
        ddB: ddB[j, l] = d^2 B / d theta_j d theta_l, symmetric in (j, l).
            Shape (n, n, 6+n, p+n).
    """

    B: np.ndarray
    dB: np.ndarray
    ddB: np.ndarray


# --------------------------------------------------------------- small vector helpers
@njit(**_JIT)
def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Write the cross product a x b into out (out must not alias a or b)."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(**_JIT)
def _cross_add(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """Add the cross product a x b to out."""
    out[0] += a[1] * b[2] - a[2] * b[1]
    out[1] += a[2] * b[0] - a[0] * b[2]
    out[2] += a[0] * b[1] - a[1] * b[0]


@njit(**_JIT)
def _dot3(a: np.ndarray, b: np.ndarray) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(**_JIT)
def _chain_geometry(lengths: np.ndarray, axes: np.ndarray, theta: np.ndarray):
    """Link rotations R_{1,i} (L, 3, 3), link origins p_{1,i} (L, 3), joint axes lambda (n, 3).

    Everything in the base frame; O_k = origins[k + 1].
    """
    n = axes.shape[0]
    rel = kin.relative_rotations(kin.joint_rotations(axes, theta))
    origins = np.zeros((n + 1, 3))
    lam = np.empty((n, 3))
    for i in range(n):
        for r in range(3):
            origins[i + 1, r] = origins[i, r] + lengths[i] * rel[i, r, 0]
            lam[i, r] = (
                rel[i, r, 0] * axes[i, 0] + rel[i, r, 1] * axes[i, 1] + rel[i, r, 2] * axes[i, 2]
            )
    return rel, origins, lam


@njit(**_JIT)
def _moment_rows(
    dst: np.ndarray,
    force: np.ndarray,
    mom: np.ndarray,
    lam: np.ndarray,
    origins: np.ndarray,
    kmax: int,
) -> None:
    """dst[:3] = force, dst[3:6] = mom, dst[6+k] = lambda_k . (mom - O_k x force), k < kmax.

    ``mom`` is the moment about the base origin; mom - O_k x force the moment about O_k.
    """
    f0, f1, f2 = force[0], force[1], force[2]
    m0, m1, m2 = mom[0], mom[1], mom[2]
    dst[0], dst[1], dst[2] = f0, f1, f2
    dst[3], dst[4], dst[5] = m0, m1, m2
    for k in range(kmax):
        o = origins[k + 1]
        dst[6 + k] = (
            lam[k, 0] * (m0 - (o[1] * f2 - o[2] * f1))
            + lam[k, 1] * (m1 - (o[2] * f0 - o[0] * f2))
            + lam[k, 2] * (m2 - (o[0] * f1 - o[1] * f0))
        )


@njit(**_JIT)
def _first_order(t, link, thr_wrench, rel, origins, lam, bt, dbt, df, dpt, rl, f, pt, mom, tmp):
    """Thruster t's column of Bt and its first joint derivatives (dbt[:link, :, t]).

    Leaves the thruster's force ``f`` and point ``pt`` (base frame) and their first
    derivatives ``df[j]``, ``dpt[j]`` in the work arrays for :func:`_second_order`.
    """
    beta = thr_wrench[t, :3]
    _cross(beta, thr_wrench[t, 3:], rl)  # r_perp = beta x (r x beta), |beta| = 1
    scale = 1.0 / _dot3(beta, beta)
    for r in range(3):
        f[r] = rel[link, r, 0] * beta[0] + rel[link, r, 1] * beta[1] + rel[link, r, 2] * beta[2]
        pt[r] = origins[link, r] + scale * (
            rel[link, r, 0] * rl[0] + rel[link, r, 1] * rl[1] + rel[link, r, 2] * rl[2]
        )
    _cross(pt, f, mom)
    _moment_rows(bt[:, t], f, mom, lam, origins, link)
    for j in range(link):  # first derivatives
        _cross(lam[j], f, df[j])
        for r in range(3):
            tmp[r] = pt[r] - origins[j + 1, r]
        _cross(lam[j], tmp, dpt[j])
        _cross(dpt[j], f, mom)
        _cross_add(pt, df[j], mom)
        _moment_rows(dbt[j, :, t], df[j], mom, lam, origins, j + 1)


@njit(**_JIT)
def _second_order(a, b, lam, origins, f, pt, df, dpt, ddf, ddp, mom, dst):
    """The (a, b) second joint derivative of the thruster's column into ``dst``."""
    _cross(lam[a], df[b], ddf)
    _cross(lam[a], dpt[b], ddp)
    _cross(ddp, f, mom)
    _cross_add(dpt[a], df[b], mom)
    _cross_add(dpt[b], df[a], mom)
    _cross_add(pt, ddf, mom)
    _moment_rows(dst, ddf, mom, lam, origins, a + 1)


@njit(**_JIT)
def thruster_columns(pk: tuple, theta: np.ndarray, second: bool):
    """Thruster columns of B and their exact joint-angle derivatives.

    Args:
        pk: Packed parameters of :func:`aiauv_gym.model.dynamics.pack_params`.
        theta: Joint angles [rad]. Shape (n,).
        second: Also compute the second derivatives (else ``ddBt`` is all zeros).

    Returns:
        ``(Bt, dBt, ddBt)`` of shapes (6+n, p), (n, 6+n, p), (n, n, 6+n, p); ddBt
        is symmetric in its first two indices (shape (0, 0, 6+n, p) without ``second``).
    """
    lengths, axes, thr_link, thr_wrench = (
        pk[packed.LENGTHS],
        pk[packed.AXES],
        pk[packed.THRUSTER_LINKS],
        pk[packed.THRUSTER_WRENCHES],
    )
    n = axes.shape[0]
    p = thr_link.shape[0]
    nd = 6 + n
    rel, origins, lam = _chain_geometry(lengths, axes, theta)
    bt = np.zeros((nd, p))
    dbt = np.zeros((n, nd, p))
    n2 = n if second else 0
    ddbt = np.zeros((n2, n2, nd, p))
    df = np.zeros((n, 3))
    dpt = np.zeros((n, 3))
    rl = np.empty(3)
    f = np.empty(3)
    pt = np.empty(3)
    mom = np.empty(3)
    ddf = np.empty(3)
    ddp = np.empty(3)
    tmp = np.empty(3)
    for t in range(p):
        link = thr_link[t]
        _first_order(t, link, thr_wrench, rel, origins, lam, bt, dbt, df, dpt, rl, f, pt, mom, tmp)
        if not second:
            continue
        for a in range(link):  # second derivatives, a <= b < link
            for b in range(a, link):
                _second_order(a, b, lam, origins, f, pt, df, dpt, ddf, ddp, mom, ddbt[a, b, :, t])
                if b != a:
                    ddbt[b, a, :, t] = ddbt[a, b, :, t]
    return bt, dbt, ddbt


@njit(**_JIT)
def directional_columns(pk: tuple, theta: np.ndarray, v: np.ndarray):
    """``Bt``, ``dBt`` and ``ddBt[v, v]`` without the full second-derivative tensor.

    :func:`thruster_columns` with ``second=True`` followed by :func:`_along`'s
    ``ddBt[v, v] = sum_jl v_j v_l ddBt_jl``, bit for bit: the same arithmetic per
    thruster column, summed in the same (j, l) order; only the terms of the zero
    entries of ddBt (joints distal to the thruster) are left out, and adding a
    (signed) zero never changes a sum that starts at +0.

    Returns:
        ``(Bt, dBt, ddBt[v, v])`` of shapes (6+n, p), (n, 6+n, p), (6+n, p).
    """
    lengths, axes, thr_link, thr_wrench = (
        pk[packed.LENGTHS],
        pk[packed.AXES],
        pk[packed.THRUSTER_LINKS],
        pk[packed.THRUSTER_WRENCHES],
    )
    n = axes.shape[0]
    p = thr_link.shape[0]
    nd = 6 + n
    rel, origins, lam = _chain_geometry(lengths, axes, theta)
    bt = np.zeros((nd, p))
    dbt = np.zeros((n, nd, p))
    ddbv = np.zeros((nd, p))
    dd = np.empty((n, n, nd))  # ddBt[:, :, :, t] of one thruster
    df = np.zeros((n, 3))
    dpt = np.zeros((n, 3))
    rl = np.empty(3)
    f = np.empty(3)
    pt = np.empty(3)
    mom = np.empty(3)
    ddf = np.empty(3)
    ddp = np.empty(3)
    tmp = np.empty(3)
    for t in range(p):
        link = thr_link[t]
        _first_order(t, link, thr_wrench, rel, origins, lam, bt, dbt, df, dpt, rl, f, pt, mom, tmp)
        for a in range(link):  # second derivatives, a <= b < link (zero rows as there)
            for b in range(a, link):
                for r in range(nd):
                    dd[a, b, r] = 0.0
                _second_order(a, b, lam, origins, f, pt, df, dpt, ddf, ddp, mom, dd[a, b])
                if b != a:
                    dd[b, a, :] = dd[a, b, :]
        for j in range(link):  # the (j, l) order of _along
            vj = v[j]
            for l in range(link):
                vjl = vj * v[l]
                for r in range(nd):
                    ddbv[r, t] += vjl * dd[j, l, r]
    return bt, dbt, ddbv


@njit(**_JIT)
def actuator_matrix_derivatives_kernel(pk: tuple, theta: np.ndarray):
    """Full B (6+n, p+n), dB (n, 6+n, p+n), ddB (n, n, 6+n, p+n) from the packed parameters."""
    n = pk[packed.AXES].shape[0]
    p = pk[packed.THRUSTER_LINKS].shape[0]
    nd = 6 + n
    bt, dbt, ddbt = thruster_columns(pk, theta, True)
    b = np.zeros((nd, p + n))
    db = np.zeros((n, nd, p + n))
    ddb = np.zeros((n, n, nd, p + n))
    b[:, :p] = bt
    db[:, :, :p] = dbt
    ddb[:, :, :, :p] = ddbt
    for k in range(n):
        b[6 + k, p + k] = 1.0
    return b, db, ddb


# ------------------------------------------------------------------- linear algebra
@njit(**_JIT)
def _gram(bt: np.ndarray) -> np.ndarray:
    """G = B B^T = Bt Bt^T + diag(0_6, I_n) (joint columns are (0; I)). Shape (6+n, 6+n)."""
    nd, p = bt.shape
    g = np.zeros((nd, nd))
    for a in range(nd):
        for b in range(a + 1):
            acc = 0.0
            for t in range(p):
                acc += bt[a, t] * bt[b, t]
            g[a, b] = acc
            g[b, a] = acc
    for k in range(6, nd):
        g[k, k] += 1.0
    return g


@njit(**_JIT)
def _cholesky(g: np.ndarray):
    """Lower Cholesky factor of g and whether it succeeded (g numerically positive definite)."""
    nd = g.shape[0]
    low = np.zeros((nd, nd))
    for j in range(nd):
        s = g[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return low, False
        d = np.sqrt(s)
        low[j, j] = d
        for i in range(j + 1, nd):
            s = g[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / d
    return low, True


@njit(**_JIT)
def _chol_solve(low: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve (L L^T) X = rhs for a matrix rhs (nd, k)."""
    nd, k = rhs.shape
    x = rhs.copy()
    for c in range(k):
        for i in range(nd):
            s = x[i, c]
            for m in range(i):
                s -= low[i, m] * x[m, c]
            x[i, c] = s / low[i, i]
        for i in range(nd - 1, -1, -1):
            s = x[i, c]
            for m in range(i + 1, nd):
                s -= low[m, i] * x[m, c]
            x[i, c] = s / low[i, i]
    return x


@njit(**_JIT)
def _inner(a: np.ndarray, b: np.ndarray) -> float:
    """Frobenius inner product <a, b> = sum a_ij b_ij of two 2-D arrays."""
    acc = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            acc += a[i, j] * b[i, j]
    return acc


@njit(**_JIT)
def _tr_prod(a: np.ndarray, b: np.ndarray) -> float:
    """tr(a b) for square a, b."""
    acc = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            acc += a[i, j] * b[j, i]
    return acc


# --------------------------------------------------------------------- the index
@njit(**_JIT)
def _regular_index(bt, dbt, ddbt, low, sigma):
    """Gradient and Hessian of sigma through Cholesky solves (G well conditioned).

    With W = G^-1 Bt, Y_j = G^-1 dBt_j, E = Bt^T W, C_j = Bt^T Y_j, Z_j = Y_j E:
    t_j = 2<W, dBt_j>, tr(G^-1 dG_l G^-1 dG_j) = 2 tr(C_l C_j) + 2<dBt_l, Z_j>,
    tr(G^-1 ddG_jl) = 2<W, ddBt_jl> + 2<dBt_l, Y_j>.
    """
    n, nd, p = dbt.shape
    rhs = np.empty((nd, p * (n + 1)))
    rhs[:, :p] = bt
    for j in range(n):
        rhs[:, p * (j + 1) : p * (j + 2)] = dbt[j]
    sol = _chol_solve(low, rhs)
    w = np.ascontiguousarray(sol[:, :p])
    e = bt.T @ w
    tr_j = np.empty(n)
    cmat = np.empty((n, p, p))
    ys = np.empty((n, nd, p))
    zs = np.empty((n, nd, p))
    for j in range(n):
        ys[j] = sol[:, p * (j + 1) : p * (j + 2)]
        tr_j[j] = 2.0 * _inner(w, dbt[j])
        cmat[j] = bt.T @ ys[j]
        zs[j] = ys[j] @ e
    grad = sigma * tr_j
    hess = np.empty((n, n))
    for j in range(n):
        for l in range(j + 1):
            tr_second = 2.0 * (_inner(w, ddbt[j, l]) + _inner(dbt[l], ys[j]))
            tr_pair = 2.0 * (_tr_prod(cmat[l], cmat[j]) + _inner(dbt[l], zs[j]))
            h = sigma * (tr_j[j] * tr_j[l] - tr_pair + tr_second)
            hess[j, l] = h
            hess[l, j] = h
    return grad, hess


@njit(**_JIT)
def _adjugate_gradient(bt: np.ndarray, dbt: np.ndarray):
    """Sigma = prod(mu) and grad_j = tr(adj(G) dG_j) = 2<adj(G) Bt, dBt_j>, valid for any G."""
    g = _gram(bt)
    mu, u = np.linalg.eigh(g)
    nd = mu.shape[0]
    cof = np.empty(nd)
    for i in range(nd):
        c = 1.0
        for k in range(nd):
            if k != i:
                c *= mu[k]
        cof[i] = c
    adj = (u * cof) @ u.T
    ab = adj @ bt
    n = dbt.shape[0]
    grad = np.empty(n)
    for j in range(n):
        grad[j] = 2.0 * _inner(ab, dbt[j])
    sigma = 1.0
    for i in range(nd):
        sigma *= mu[i]
    return max(sigma, 0.0), grad


@njit(**_JIT)
def _singular_index(pk: tuple, theta: np.ndarray, bt: np.ndarray, dbt: np.ndarray):
    """Adjugate gradient and central-difference Hessian (near-singular G)."""
    n = theta.shape[0]
    sigma, grad = _adjugate_gradient(bt, dbt)
    hess = np.empty((n, n))
    th = theta.copy()
    h = HESSIAN_FD_STEP
    for l in range(n):
        th[l] = theta[l] + h
        bp, dbp, _ = thruster_columns(pk, th, False)
        _, gp = _adjugate_gradient(bp, dbp)
        th[l] = theta[l] - h
        bm, dbm, _ = thruster_columns(pk, th, False)
        _, gm = _adjugate_gradient(bm, dbm)
        th[l] = theta[l]
        hess[:, l] = (gp - gm) / (2.0 * h)
    return sigma, grad, 0.5 * (hess + hess.T)


@njit(**_JIT)
def _factor(bt: np.ndarray):
    """Cholesky factor of G = B B^T, sigma = det G, and whether the analytic path applies.

    The analytic path needs Cholesky to succeed and sigma > SINGULAR_RTOL * prod(diag G)
    (see the module docstring).
    """
    g = _gram(bt)
    low, ok = _cholesky(g)
    scale = 1.0
    for i in range(g.shape[0]):
        scale *= g[i, i]
    sigma = 1.0
    if ok:
        for i in range(g.shape[0]):
            sigma *= low[i, i] * low[i, i]
    return low, sigma, ok and sigma > SINGULAR_RTOL * scale


@njit(**_JIT)
def actuation_index_kernel(pk: tuple, theta: np.ndarray):
    """sigma_b = det(B B^T), its gradient (n,) and Hessian (n, n) from the packed parameters.

    No validation: ``theta`` must be a finite float64 array of shape (n,).

    Returns:
        ``(sigma, grad, hess)``.
    """
    bt, dbt, ddbt = thruster_columns(pk, theta, True)
    low, sigma, regular = _factor(bt)
    if regular:
        grad, hess = _regular_index(bt, dbt, ddbt, low, sigma)
        return sigma, grad, hess
    return _singular_index(pk, theta, bt, dbt)


@njit(**_JIT)
def _along(dbt: np.ndarray, ddbt: np.ndarray, v: np.ndarray):
    """dBt[v] = sum_j v_j dBt_j and ddBt[v, v] = sum_jl v_j v_l ddBt_jl. Shapes (nd, p)."""
    n, nd, p = dbt.shape
    dbv = np.zeros((nd, p))
    ddbv = np.zeros((nd, p))
    for j in range(n):
        vj = v[j]
        for a in range(nd):
            for b in range(p):
                dbv[a, b] += vj * dbt[j, a, b]
        for l in range(n):
            vjl = vj * v[l]
            for a in range(nd):
                for b in range(p):
                    ddbv[a, b] += vjl * ddbt[j, l, a, b]
    return dbv, ddbv


@njit(**_JIT)
def _along_first(dbt: np.ndarray, v: np.ndarray) -> np.ndarray:
    """dBt[v] = sum_j v_j dBt_j, in :func:`_along`'s order. Shape (nd, p)."""
    n, nd, p = dbt.shape
    dbv = np.zeros((nd, p))
    for j in range(n):
        vj = v[j]
        for a in range(nd):
            for b in range(p):
                dbv[a, b] += vj * dbt[j, a, b]
    return dbv


@njit(**_JIT)
def _regular_directional(bt, dbt, ddbv, v, low, sigma):
    """Gradient and v^T Hess v: the Hessian formula of :func:`_regular_index` along one v.

    By linearity, v^T Hess v is that formula with dBt_j -> dBt[v], ddBt_jl ->
    ddBt[v, v] (``ddbv``, from :func:`directional_columns`); two p-column Cholesky
    solves instead of (n + 1) p, and no n x n loop.
    """
    n, nd, p = dbt.shape
    dbv = _along_first(dbt, v)
    rhs = np.empty((nd, 2 * p))
    rhs[:, :p] = bt
    rhs[:, p:] = dbv
    sol = _chol_solve(low, rhs)
    w = np.ascontiguousarray(sol[:, :p])
    y = np.ascontiguousarray(sol[:, p:])
    e = bt.T @ w
    c = bt.T @ y
    z = y @ e
    grad = np.empty(n)
    for j in range(n):
        grad[j] = 2.0 * sigma * _inner(w, dbt[j])
    t_v = 2.0 * _inner(w, dbv)
    tr_second = 2.0 * (_inner(w, ddbv) + _inner(dbv, y))
    tr_pair = 2.0 * (_tr_prod(c, c) + _inner(dbv, z))
    return grad, sigma * (t_v * t_v - tr_pair + tr_second)


@njit(**_JIT)
def actuation_index_directional_kernel(pk: tuple, theta: np.ndarray, v: np.ndarray):
    """sigma_b, its gradient (n,) and the second derivative along v, v^T Hess v.

    What an ECBF row of sigma_b needs (v = theta_dot: the drift theta_dot^T H theta_dot)
    at a fraction of :func:`actuation_index_kernel`'s cost. Same two paths: analytic
    where G is well conditioned, else the adjugate gradient and a central difference
    of it along v (step ``HESSIAN_FD_STEP`` along v / |v|). No validation: ``theta``
    and ``v`` must be finite float64 arrays of shape (n,).

    Returns:
        ``(sigma, grad, vHv)``.
    """
    bt, dbt, ddbv = directional_columns(pk, theta, v)
    low, sigma, regular = _factor(bt)
    if regular:
        grad, q = _regular_directional(bt, dbt, ddbv, v, low, sigma)
        return sigma, grad, q
    sigma, grad = _adjugate_gradient(bt, dbt)
    norm = np.sqrt(np.sum(v * v))
    if norm == 0.0:
        return sigma, grad, 0.0
    u = v / norm
    h = HESSIAN_FD_STEP
    bp, dbp, _ = thruster_columns(pk, theta + h * u, False)
    _, gp = _adjugate_gradient(bp, dbp)
    bm, dbm, _ = thruster_columns(pk, theta - h * u, False)
    _, gm = _adjugate_gradient(bm, dbm)
    return sigma, grad, norm * norm * np.sum((gp - gm) * u) / (2.0 * h)


@njit(**_JIT)
def actuation_index_gradient(pk: tuple, theta: np.ndarray) -> np.ndarray:
    """Gradient d sigma_b / d theta (n,) alone: Cholesky solves where G is regular, else adjugate.

    grad_j = sigma tr(G^-1 dG_j) = 2 sigma <G^-1 Bt, dBt_j> (module docstring);
    near-singular G takes the adjugate form, valid for any G. The certificate's tail
    bound uses it. No validation: ``theta`` must be a finite float64 array (n,).
    """
    bt, dbt, _ = thruster_columns(pk, theta, False)
    low, sigma, regular = _factor(bt)
    if not regular:
        _, grad = _adjugate_gradient(bt, dbt)
        return grad
    w = _chol_solve(low, bt)
    n = dbt.shape[0]
    grad = np.empty(n)
    for j in range(n):
        grad[j] = sigma * (2.0 * _inner(w, dbt[j]))
    return grad


@njit(**_JIT)
def gram_determinant(b: np.ndarray) -> float:
    """det(B B^T) of a full matrix B (rows <= columns), e.g. ``ctx.terms.B``.

    Through a Cholesky factorisation of B B^T (prod of squared pivots); where that
    fails (numerically singular) through LU, as ``np.linalg.det`` does.
    """
    g = b @ b.T
    low, ok = _cholesky(g)
    if not ok:
        return np.linalg.det(g)
    out = 1.0
    for i in range(g.shape[0]):
        out *= low[i, i] * low[i, i]
    return out


# ------------------------------------------------------------------- public wrappers
def actuator_matrix_derivatives(model: AIAUV, theta: object) -> ActuatorMatrixDerivatives:
    """B(theta) with its exact first and second joint-angle derivatives.

    Args:
        model: The vehicle model.
        theta: Joint angles [rad]. Shape (n,).

    Returns:
        ``(B, dB, ddB)`` of shapes (6+n, p+n), (n, 6+n, p+n), (n, n, 6+n, p+n), in the
        base frame; thruster columns per N of thrust, joint columns (0; I).

    Raises:
        InputShapeError: If theta does not have shape (n,).
        NonFiniteError: If theta contains NaN or infinity.
    """
    th = as_vector(theta, model.n_joints, "theta")
    return ActuatorMatrixDerivatives(*actuator_matrix_derivatives_kernel(model._pk, th))


def actuation_index(model: AIAUV, theta: object) -> ActuationIndex:
    """Actuation index sigma_b = det(B(theta) B(theta)^T) (5.13) with gradient and Hessian.

    Exact and analytic where G = B B^T is well conditioned; at (near-)singular G the
    gradient comes from the adjugate and the Hessian from central differences of it
    (see the module docstring).

    Args:
        model: The vehicle model.
        theta: Joint angles [rad]. Shape (n,).

    Returns:
        ``ActuationIndex(value, gradient (n,), hessian (n, n))``.

    Raises:
        InputShapeError: If theta does not have shape (n,).
        NonFiniteError: If theta contains NaN or infinity.
    """
    th = as_vector(theta, model.n_joints, "theta")
    sigma, grad, hess = actuation_index_kernel(model.packed_params, th)
    return ActuationIndex(float(sigma), grad, hess)
