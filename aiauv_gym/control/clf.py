r"""Rapidly exponentially stabilising control Lyapunov functions (RES-CLFs).

Every equality task :math:`y \in \mathbb{R}^{d}` of relative degree :math:`r \in \{1, 2\}`
has transverse dynamics (thesis eqs. 5.61-5.65)

.. math::

    \dot\eta = F \eta + G (b(x) + A(x) u),

with :math:`\eta = (y, \dot y)` and

.. math::

    F = \begin{bmatrix} 0 & I \\ 0 & 0 \end{bmatrix}, \quad
    G = \begin{bmatrix} 0 \\ I \end{bmatrix} \quad (r = 2), \qquad
    F = 0, \quad G = I \quad (r = 1).

:class:`RESCLF` builds :math:`V_\epsilon(\eta) = \eta^T P_\epsilon \eta` from the
continuous algebraic Riccati equation (thesis Section 2.4.1 and eqs. 5.66-5.71) and turns
it into the linear CLF row :math:`L_{\bar g} V_\epsilon\, u \le -\tfrac{\gamma}{\epsilon}
V_\epsilon - L_{\bar f} V_\epsilon + \delta` of the QP (5.69).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from aiauv_gym._validation import as_array, as_vector
from aiauv_gym.errors import InputShapeError, NonFiniteError, ParameterError


class LieDerivatives(NamedTuple):
    r"""Lie derivatives of :math:`V_\epsilon` along the transverse dynamics.

    Attributes:
        lf: :math:`L_{\bar f} V_\epsilon(\eta)`, a float (5.70).
        lg: :math:`L_{\bar g} V_\epsilon(\eta)`. Shape (m,) (5.71).
    """

    lf: float
    lg: np.ndarray


class CLFConstraint(NamedTuple):
    r"""One relaxed CLF constraint :math:`a^T u \le \mathrm{rhs} + \delta` (5.69).

    Attributes:
        a: Row :math:`L_{\bar g} V_\epsilon`. Shape (m,).
        rhs: :math:`-\tfrac{\gamma}{\epsilon} V_\epsilon - L_{\bar f} V_\epsilon`, a float.
    """

    a: np.ndarray
    rhs: float


def transverse_matrices(dim: int, relative_degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Return the chain-of-integrators matrices ``(F, G)`` of (5.64)/(5.65).

    Args:
        dim: Task dimension :math:`d`.
        relative_degree: 1 or 2.

    Returns:
        ``F`` of shape (r d, r d) and ``G`` of shape (r d, d).
    """
    eye = np.eye(dim)
    if relative_degree == 1:
        return np.zeros((dim, dim)), eye
    zero = np.zeros((dim, dim))
    F = np.block([[zero, eye], [zero, zero]])
    G = np.vstack([zero, eye])
    return F, G


def _check_positive_definite(Q: np.ndarray) -> None:
    """Raise :class:`ParameterError` unless ``Q`` is symmetric positive definite."""
    if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-12):
        raise ParameterError("Q must be symmetric")
    if np.linalg.eigvalsh(Q).min() <= 0.0:
        raise ParameterError("Q must be positive definite")


class RESCLF:
    r"""RES-CLF :math:`V_\epsilon(\eta) = \eta^T P_\epsilon \eta` of one equality task.

    :math:`P = P^T > 0` solves the continuous algebraic Riccati equation (2.45)/(5.68)

    .. math::

        F^T P + P F - P G G^T P + Q = 0,

    and the rate is set by :math:`\epsilon` through (5.66)/(5.67):

    .. math::

        P_\epsilon = M_\epsilon P M_\epsilon, \quad
        M_\epsilon = \mathrm{diag}(I/\epsilon, I) \ (r = 2), \quad
        M_\epsilon = I/\epsilon \ (r = 1).

    With :math:`\gamma = \lambda_{\min}(Q)/\lambda_{\max}(P)`, any input satisfying
    :math:`L_{\bar f} V_\epsilon + L_{\bar g} V_\epsilon u \le -\tfrac{\gamma}{\epsilon}
    V_\epsilon` gives :math:`V_\epsilon(t) \le e^{-\gamma t/\epsilon} V_\epsilon(0)` (2.43).
    The theory asks for :math:`0 < \epsilon < 1`; any :math:`\epsilon > 0` is accepted.

    Args:
        dim: Task dimension :math:`d` (size of :math:`y`).
        relative_degree: Relative degree :math:`r` of the task, 1 or 2.
        epsilon: Rate parameter :math:`\epsilon > 0` [-] (smaller is faster).
        Q: Symmetric positive definite weight of the Riccati equation. Shape (r d, r d).
            Defaults to the identity, as in the thesis.

    Raises:
        ParameterError: If ``dim`` is not a positive integer, ``relative_degree`` is not
            1 or 2, ``epsilon`` is not a positive finite number or ``Q`` is not symmetric
            positive definite.
        InputShapeError: If ``Q`` has the wrong shape.
    """

    def __init__(
        self,
        dim: int,
        relative_degree: int,
        epsilon: float,
        Q: np.ndarray | None = None,
    ) -> None:
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
            raise ParameterError(f"dim must be a positive integer, got {dim!r}")
        if relative_degree not in (1, 2):
            raise ParameterError(f"relative_degree must be 1 or 2, got {relative_degree!r}")
        epsilon = float(epsilon)
        if not np.isfinite(epsilon) or epsilon <= 0.0:
            raise ParameterError(f"epsilon must be positive and finite, got {epsilon}")
        self._dim = int(dim)
        self._degree = int(relative_degree)
        self._epsilon = epsilon
        n = self._degree * self._dim
        self._Q = np.eye(n) if Q is None else as_array(Q, (n, n), "Q")
        _check_positive_definite(self._Q)
        self._F, self._G = transverse_matrices(self._dim, self._degree)
        R = np.eye(self._dim)
        P = scipy.linalg.solve_continuous_are(self._F, self._G, self._Q, R)
        self._P = 0.5 * (P + P.T)
        self._P_eps = self._scale(self._P)
        self._gamma = float(np.linalg.eigvalsh(self._Q).min() / np.linalg.eigvalsh(self._P).max())

    def _scale(self, P: np.ndarray) -> np.ndarray:
        r"""Return :math:`M_\epsilon P M_\epsilon`."""
        scale = np.ones(self._degree * self._dim)
        scale[: self._dim] = 1.0 / self._epsilon
        return scale[:, None] * P * scale[None, :]

    @property
    def dim(self) -> int:
        """Task dimension :math:`d`."""
        return self._dim

    @property
    def relative_degree(self) -> int:
        """Relative degree :math:`r` (1 or 2)."""
        return self._degree

    @property
    def epsilon(self) -> float:
        r"""Rate parameter :math:`\epsilon` [-]."""
        return self._epsilon

    @property
    def Q(self) -> np.ndarray:
        """Riccati weight :math:`Q`. Shape (r d, r d)."""
        return self._Q.copy()

    @property
    def P(self) -> np.ndarray:
        """Riccati solution :math:`P`. Shape (r d, r d)."""
        return self._P.copy()

    @property
    def P_eps(self) -> np.ndarray:
        r"""Scaled matrix :math:`P_\epsilon = M_\epsilon P M_\epsilon`. Shape (r d, r d)."""
        return self._P_eps.copy()

    @property
    def gamma(self) -> float:
        r""":math:`\gamma = \lambda_{\min}(Q) / \lambda_{\max}(P)` [-]."""
        return self._gamma

    @property
    def rate(self) -> float:
        r"""Guaranteed exponential decay rate :math:`\gamma / \epsilon` of :math:`V` [1/s]."""
        return self._gamma / self._epsilon

    @property
    def F(self) -> np.ndarray:
        """Drift matrix :math:`F` of the transverse dynamics. Shape (r d, r d)."""
        return self._F.copy()

    @property
    def G(self) -> np.ndarray:
        """Input matrix :math:`G` of the transverse dynamics. Shape (r d, d)."""
        return self._G.copy()

    def _eta(self, eta: object) -> np.ndarray:
        r"""Validate the transverse state :math:`\eta`."""
        return as_vector(eta, self._degree * self._dim, "eta")

    def _task_terms(self, A: object, b: object) -> tuple[np.ndarray, np.ndarray]:
        """Validate the decoupling matrix ``A`` (d, m) and the drift ``b`` (d,)."""
        A_arr = np.asarray(A, dtype=np.float64)
        if A_arr.ndim != 2 or A_arr.shape[0] != self._dim or A_arr.shape[1] < 1:
            raise InputShapeError(f"A must have shape ({self._dim}, m), got {A_arr.shape}")
        if not np.all(np.isfinite(A_arr)):
            raise NonFiniteError("A contains NaN or infinite entries")
        return A_arr, as_vector(b, self._dim, "b")

    def value(self, eta: object) -> float:
        r"""Evaluate :math:`V_\epsilon(\eta) = \eta^T P_\epsilon \eta`.

        Args:
            eta: Transverse state :math:`(y, \dot y)` (r = 2) or :math:`y` (r = 1).
                Shape (r d,).

        Returns:
            The CLF value (>= 0).
        """
        e = self._eta(eta)
        return float(e @ self._P_eps @ e)

    def lie_derivatives(self, eta: object, A: object, b: object) -> LieDerivatives:
        r"""Lie derivatives of :math:`V_\epsilon` along (5.63), eqs. (5.70)-(5.71).

        .. math::

            L_{\bar f} V_\epsilon = \eta^T (F^T P_\epsilon + P_\epsilon F) \eta
                + 2 \eta^T P_\epsilon G b, \qquad
            L_{\bar g} V_\epsilon = 2 \eta^T P_\epsilon G A,

        so that :math:`\dot V_\epsilon = L_{\bar f} V_\epsilon + L_{\bar g} V_\epsilon u`.

        Args:
            eta: Transverse state. Shape (r d,).
            A: Decoupling matrix :math:`A(x)` of :math:`y^{(r)} = b + A u`. Shape (d, m).
            b: Drift :math:`b(x)`. Shape (d,).

        Returns:
            ``LieDerivatives(lf, lg)`` with ``lg`` of shape (m,).

        Raises:
            InputShapeError: If a shape is wrong.
            NonFiniteError: If an input contains NaN or infinity.
        """
        e = self._eta(eta)
        A_arr, b_vec = self._task_terms(A, b)
        Pe = self._P_eps @ e
        w = 2.0 * (self._G.T @ Pe)
        lf = float(2.0 * Pe @ (self._F @ e) + w @ b_vec)
        return LieDerivatives(lf, w @ A_arr)

    def constraint(self, eta: object, A: object, b: object) -> CLFConstraint:
        r"""CLF row :math:`a^T u \le \mathrm{rhs} + \delta` of (5.69).

        .. math::

            a = L_{\bar g} V_\epsilon, \qquad
            \mathrm{rhs} = -\frac{\gamma}{\epsilon} V_\epsilon(\eta) - L_{\bar f} V_\epsilon.

        Args:
            eta: Transverse state. Shape (r d,).
            A: Decoupling matrix. Shape (d, m).
            b: Drift. Shape (d,).

        Returns:
            ``CLFConstraint(a, rhs)`` with ``a`` of shape (m,).

        Raises:
            InputShapeError: If a shape is wrong.
            NonFiniteError: If an input contains NaN or infinity.
        """
        lie = self.lie_derivatives(eta, A, b)
        rhs = -self.rate * self.value(eta) - lie.lf
        return CLFConstraint(lie.lg, float(rhs))

    def row_terms(
        self, eta: np.ndarray, A: np.ndarray, b: np.ndarray
    ) -> tuple[np.ndarray, float, float]:
        r"""``(a, rhs, V)`` of :meth:`constraint` and :meth:`value` in one pass, unchecked.

        The controller's hot path: the arguments must already be finite float64
        arrays of the right shapes (the tasks build them from a validated state).
        """
        Pe = self._P_eps @ eta
        w = 2.0 * (self._G.T @ Pe)
        v = float(eta @ Pe)
        lf = float(2.0 * Pe @ (self._F @ eta) + w @ b)
        return w @ A, -self.rate * v - lf, v
