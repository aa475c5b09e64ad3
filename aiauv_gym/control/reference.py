r"""Third-order reference models that smooth step set-points (thesis Section 5.3.5).

:class:`ThirdOrderReference` filters a piecewise-constant reference
:math:`\sigma_r \in \mathbb{R}^d` through (5.72)

.. math::

    \sigma_d^{(3)} + (2\Lambda + I)\Omega \ddot\sigma_d
        + (2\Lambda + I)\Omega^2 \dot\sigma_d + \Omega^3 \sigma_d = \Omega^3 \sigma_r,

with diagonal :math:`\Lambda` (relative damping) and :math:`\Omega` (natural frequencies
[rad/s]). Per component the characteristic polynomial is
:math:`(s + \omega)(s^2 + 2\lambda\omega s + \omega^2)`; :math:`\lambda = 1` gives a triple
pole at :math:`-\omega` and a monotone step response without overshoot.

:class:`PoseReference` filters an end-effector pose :math:`\sigma_r = (p_d, q_d) \in
\mathbb{R}^7` componentwise, as the thesis does, and maps the quaternion derivatives to
body-frame angular velocity and acceleration (5.73)-(5.78).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg

from aiauv_gym._validation import as_vector
from aiauv_gym.errors import InputShapeError, NonFiniteError, ParameterError


class ReferenceState(NamedTuple):
    r"""Output of a reference filter at one instant.

    Attributes:
        value: :math:`\sigma_d`. Shape (d,).
        velocity: :math:`\dot\sigma_d`. Shape (d,).
        acceleration: :math:`\ddot\sigma_d`. Shape (d,).
    """

    value: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


class PoseTarget(NamedTuple):
    r"""Smoothed end-effector pose target and its derivatives.

    Attributes:
        position: Desired position :math:`p_d` in the world frame [m]. Shape (3,).
        velocity: :math:`v_d = \dot p_d` in the world frame [m/s]. Shape (3,).
        acceleration: :math:`a_d = \ddot p_d` in the world frame [m/s^2]. Shape (3,).
        quaternion: Unit quaternion :math:`q_d = (\eta, \epsilon_1, \epsilon_2,
            \epsilon_3)`, scalar first, end-effector to world. Shape (4,).
        angular_velocity: :math:`\omega_d` in the end-effector (body) frame [rad/s].
            Shape (3,).
        angular_acceleration: :math:`\dot\omega_d` in the end-effector frame [rad/s^2].
            Shape (3,).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    quaternion: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray


def quaternion_rate_matrix(q: np.ndarray) -> np.ndarray:
    r"""Return :math:`T_q(q)` of (4.10), with :math:`\dot q = T_q(q)\,\omega`.

    .. math::

        T_q(q) = \frac{1}{2}\begin{bmatrix}
            -\epsilon_1 & -\epsilon_2 & -\epsilon_3 \\
            \eta & -\epsilon_3 & \epsilon_2 \\
            \epsilon_3 & \eta & -\epsilon_1 \\
            -\epsilon_2 & \epsilon_1 & \eta \end{bmatrix},

    where :math:`\omega` is the body-frame angular velocity, i.e.
    :math:`\dot q = \tfrac{1}{2} q \otimes (0, \omega)`. :math:`T_q` is linear in its
    argument, so :math:`\dot T_q(q) = T_q(\dot q)`.

    Args:
        q: Quaternion (scalar first), not necessarily unit. Shape (4,).

    Returns:
        :math:`T_q(q)`. Shape (4, 3).
    """
    eta, e1, e2, e3 = q
    return 0.5 * np.array(
        [[-e1, -e2, -e3], [eta, -e3, e2], [e3, eta, -e1], [-e2, e1, eta]], dtype=np.float64
    )


def quaternion_rate_pinv(q: np.ndarray) -> np.ndarray:
    r"""Return the Moore-Penrose pseudoinverse :math:`T_q^\dagger(q)`.

    The columns of :math:`T_q(q)` are orthogonal with norm :math:`\|q\|/2`, so
    :math:`T_q^\dagger = 4 T_q^T / \|q\|^2` (:math:`= 4 T_q^T` for a unit quaternion).

    Args:
        q: Non-zero quaternion (scalar first). Shape (4,).

    Returns:
        :math:`T_q^\dagger(q)`. Shape (3, 4).
    """
    return 4.0 * quaternion_rate_matrix(q).T / float(q @ q)


def _diagonal(value: object, dim: int, name: str) -> np.ndarray:
    """Return a positive scalar or length-``dim`` vector as a length-``dim`` vector."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(dim, float(arr))
    if arr.shape != (dim,):
        raise InputShapeError(f"{name} must be a scalar or have shape ({dim},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ParameterError(f"{name} must be positive and finite, got {arr}")
    return arr


def _time_step(dt: object) -> float:
    """Validate a positive finite time step [s]."""
    value = float(dt)
    if not np.isfinite(value) or value <= 0.0:
        raise ParameterError(f"dt must be positive and finite, got {dt!r}")
    return value


class ThirdOrderReference:
    r"""Third-order linear reference filter (5.72) for a vector of any dimension.

    The state :math:`x = (\sigma_d, \dot\sigma_d, \ddot\sigma_d) \in \mathbb{R}^{3d}`
    obeys :math:`\dot x = A x + B \sigma_r`. :meth:`step` holds :math:`\sigma_r`
    constant over the step and integrates exactly:

    .. math::

        \exp\left(\begin{bmatrix} A & B \\ 0 & 0 \end{bmatrix} \Delta t\right)
        = \begin{bmatrix} \Phi & \Gamma \\ 0 & I \end{bmatrix}, \qquad
        x_{k+1} = \Phi x_k + \Gamma \sigma_r.

    :math:`(\Phi, \Gamma)` are computed once per distinct ``dt`` and cached. The filter
    starts at rest at zero; call :meth:`reset` to start elsewhere.

    Args:
        dim: Dimension :math:`d` of :math:`\sigma`.
        damping: Relative damping ratios, the diagonal of :math:`\Lambda` [-]. A scalar or
            shape (d,). Must be positive.
        natural_frequency: Natural frequencies, the diagonal of :math:`\Omega` [rad/s]. A
            scalar or shape (d,). Must be positive.

    Raises:
        ParameterError: If ``dim`` is not a positive integer or a gain is not positive.
        InputShapeError: If a gain vector has the wrong shape.
    """

    def __init__(
        self,
        dim: int,
        damping: float | np.ndarray = 1.0,
        natural_frequency: float | np.ndarray = 0.12,
    ) -> None:
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
            raise ParameterError(f"dim must be a positive integer, got {dim!r}")
        self._dim = int(dim)
        self._damping = _diagonal(damping, self._dim, "damping")
        self._omega = _diagonal(natural_frequency, self._dim, "natural_frequency")
        self._A, self._B = self._continuous_matrices()
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._x = np.zeros(3 * self._dim)

    def _continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        r"""Return ``(A, B)`` of :math:`\dot x = A x + B \sigma_r`, shapes (3d, 3d), (3d, d)."""
        d, w, k = self._dim, self._omega, 2.0 * self._damping + 1.0
        A = np.zeros((3 * d, 3 * d))
        A[:d, d : 2 * d] = np.eye(d)
        A[d : 2 * d, 2 * d :] = np.eye(d)
        A[2 * d :, :d] = np.diag(-(w**3))
        A[2 * d :, d : 2 * d] = np.diag(-k * w**2)
        A[2 * d :, 2 * d :] = np.diag(-k * w)
        B = np.zeros((3 * d, d))
        B[2 * d :, :] = np.diag(w**3)
        return A, B

    def _discrete_matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the cached exact discretisation ``(Phi, Gamma)`` for step ``dt``."""
        if dt not in self._cache:
            n, d = 3 * self._dim, self._dim
            augmented = np.zeros((n + d, n + d))
            augmented[:n, :n] = self._A
            augmented[:n, n:] = self._B
            E = scipy.linalg.expm(augmented * dt)
            if len(self._cache) >= 16:
                self._cache.clear()
            self._cache[dt] = (E[:n, :n], E[:n, n:])
        return self._cache[dt]

    @property
    def dim(self) -> int:
        """Dimension :math:`d` of the filtered signal."""
        return self._dim

    @property
    def damping(self) -> np.ndarray:
        r"""Diagonal of :math:`\Lambda` [-]. Shape (d,)."""
        return self._damping.copy()

    @property
    def natural_frequency(self) -> np.ndarray:
        r"""Diagonal of :math:`\Omega` [rad/s]. Shape (d,)."""
        return self._omega.copy()

    @property
    def system_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time ``(A, B)``, shapes (3d, 3d) and (3d, d)."""
        return self._A.copy(), self._B.copy()

    @property
    def state(self) -> ReferenceState:
        r"""Current :math:`(\sigma_d, \dot\sigma_d, \ddot\sigma_d)`, each of shape (d,)."""
        d = self._dim
        x = self._x.copy()
        return ReferenceState(x[:d], x[d : 2 * d], x[2 * d :])

    def reset(
        self,
        value: object,
        velocity: object | None = None,
        acceleration: object | None = None,
    ) -> ReferenceState:
        r"""Set the filter state.

        Args:
            value: :math:`\sigma_d`. Shape (d,).
            velocity: :math:`\dot\sigma_d`. Shape (d,). Defaults to zero.
            acceleration: :math:`\ddot\sigma_d`. Shape (d,). Defaults to zero.

        Returns:
            The new state.

        Raises:
            InputShapeError: If a shape is wrong.
            NonFiniteError: If an entry is NaN or infinite.
        """
        d = self._dim
        zero = np.zeros(d)
        self._x = np.concatenate(
            [
                as_vector(value, d, "value"),
                zero if velocity is None else as_vector(velocity, d, "velocity"),
                zero if acceleration is None else as_vector(acceleration, d, "acceleration"),
            ]
        )
        return self.state

    def step(self, sigma_r: object, dt: float) -> ReferenceState:
        r"""Advance the filter by ``dt`` with the reference held at ``sigma_r``.

        Args:
            sigma_r: Reference :math:`\sigma_r`, constant over the step. Shape (d,).
            dt: Time step [s], positive.

        Returns:
            :math:`(\sigma_d, \dot\sigma_d, \ddot\sigma_d)` at the end of the step.

        Raises:
            InputShapeError: If ``sigma_r`` has the wrong shape.
            NonFiniteError: If ``sigma_r`` contains NaN or infinity.
            ParameterError: If ``dt`` is not positive and finite.
        """
        r = as_vector(sigma_r, self._dim, "sigma_r")
        Phi, Gamma = self._discrete_matrices(_time_step(dt))
        self._x = Phi @ self._x + Gamma @ r
        return self.state


def _unit_quaternion_derivatives(
    s: ReferenceState,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Normalise a filtered quaternion and differentiate the normalisation.

    With :math:`n = \|s\|` and :math:`q = s / n`:

    .. math::

        \dot n = q^T \dot s, \quad
        \ddot n = (\dot s^T \dot s + s^T \ddot s - \dot n^2) / n, \quad
        \dot q = (\dot s - \dot n q) / n, \quad
        \ddot q = (\ddot s - \ddot n q - 2 \dot n \dot q) / n.

    Returns:
        ``(q, q_dot, q_ddot)``, each of shape (4,).

    Raises:
        NonFiniteError: If the filtered quaternion has (numerically) zero norm.
    """
    n = float(np.linalg.norm(s.value))
    if n < 1e-9:
        raise NonFiniteError("the filtered quaternion has zero norm and cannot be normalised")
    q = s.value / n
    n_dot = float(q @ s.velocity)
    n_ddot = (s.velocity @ s.velocity + s.value @ s.acceleration - n_dot**2) / n
    q_dot = (s.velocity - n_dot * q) / n
    q_ddot = (s.acceleration - n_ddot * q - 2.0 * n_dot * q_dot) / n
    return q, q_dot, q_ddot


def _unit_quaternion(q: object, name: str) -> np.ndarray:
    """Validate a non-zero quaternion and return it normalised."""
    arr = as_vector(q, 4, name)
    norm = float(np.linalg.norm(arr))
    if norm < 1e-9:
        raise ParameterError(f"{name} must be a non-zero quaternion, got {arr}")
    return arr / norm


class PoseReference:
    r"""Third-order reference model for the end-effector pose (thesis Section 5.3.5).

    The reference :math:`\sigma_r = (p_d, q_d) \in \mathbb{R}^7` is filtered
    componentwise by :class:`ThirdOrderReference`. The filtered quaternion :math:`s` is
    not exactly unit, so it is normalised, :math:`q = s/\|s\|`, and the derivatives
    :math:`\dot q, \ddot q` of the normalised quaternion are used. With
    :math:`\dot q = T_q(q)\,\omega` (4.10) and body-frame :math:`\omega`:

    .. math::

        \omega_d = T_q^\dagger(q)\,\dot q, \qquad
        \dot\omega_d = T_q^\dagger(q)\left(\ddot q - T_q(\dot q)\,\omega_d\right).

    The first is (5.73). The second follows from differentiating
    :math:`\dot q = T_q(q)\omega`: :math:`\ddot q = T_q(q)\dot\omega + \dot T_q \omega`
    with :math:`\dot T_q = T_q(\dot q)` since :math:`T_q` is linear in :math:`q`; this
    is :math:`\frac{\partial T_q}{\partial q}(\dot q \otimes I_3)` of (5.75)-(5.78).
    The thesis writes the correction in (5.74) as :math:`\dot T_q(q_d)\, q_d`, which is
    dimensionally inconsistent (:math:`\dot T_q` is 4 x 3); the term it must mean is
    :math:`\dot T_q\, \omega_d`, used here. Both maps are exact for a unit quaternion
    with a tangent derivative, which is why the normalised quaternion is used.

    Quaternion sign: :math:`q` and :math:`-q` are the same attitude. When a new target
    quaternion is given to :meth:`step`, it is flipped, if needed, into the hemisphere of
    the current filtered quaternion (:math:`q_r^T s \ge 0`), so the filter takes the
    short way round and never drives :math:`s` through zero. The choice is kept while
    the same target is passed again. With equal gains on the four quaternion components
    and the filter at rest, :math:`s(t)` moves along the chord from :math:`s(0)` to
    :math:`q_r`, so :math:`\|s\| \ge 1/\sqrt{2}`.

    Args:
        damping: Relative damping, diagonal of :math:`\Lambda` [-]; a scalar or shape
            (7,) ordered (x, y, z, eta, eps1, eps2, eps3).
        natural_frequency: Natural frequencies, diagonal of :math:`\Omega` [rad/s]; a
            scalar or shape (7,).

    Raises:
        ParameterError: If a gain is not positive.
        InputShapeError: If a gain vector has the wrong shape.
    """

    def __init__(
        self,
        damping: float | np.ndarray = 1.0,
        natural_frequency: float | np.ndarray = 0.12,
    ) -> None:
        self._filter = ThirdOrderReference(7, damping, natural_frequency)
        self._target_given: np.ndarray | None = None
        self._target_used = np.zeros(4)
        self.reset(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    @property
    def state(self) -> ReferenceState:
        r"""Raw filter state :math:`(\sigma_d, \dot\sigma_d, \ddot\sigma_d)`, shapes (7,)."""
        return self._filter.state

    @property
    def target(self) -> PoseTarget:
        """The current smoothed pose target (without stepping)."""
        return self._pose_target(self._filter.state)

    @property
    def quaternion_target(self) -> np.ndarray | None:
        """The (possibly sign-flipped) unit target quaternion in use. Shape (4,)."""
        return None if self._target_given is None else self._target_used.copy()

    def reset(
        self,
        position: object,
        quaternion: object,
        velocity: object | None = None,
        angular_velocity: object | None = None,
    ) -> PoseTarget:
        r"""Start the filter at a pose, moving with constant velocities.

        The quaternion derivatives are set to :math:`\dot q = T_q(q)\omega` and
        :math:`\ddot q = T_q(\dot q)\omega` (zero angular acceleration); the linear
        acceleration is zero. The stored target is forgotten.

        Args:
            position: Position [m] in the world frame. Shape (3,).
            quaternion: Attitude quaternion, scalar first; normalised. Shape (4,).
            velocity: Linear velocity [m/s] in the world frame. Shape (3,). Default 0.
            angular_velocity: Body-frame angular velocity [rad/s]. Shape (3,). Default 0.

        Returns:
            The pose target at the new state.

        Raises:
            InputShapeError: If a shape is wrong.
            NonFiniteError: If an entry is NaN or infinite.
            ParameterError: If the quaternion is zero.
        """
        p = as_vector(position, 3, "position")
        q = _unit_quaternion(quaternion, "quaternion")
        v = np.zeros(3) if velocity is None else as_vector(velocity, 3, "velocity")
        w = (
            np.zeros(3)
            if angular_velocity is None
            else as_vector(angular_velocity, 3, "angular_velocity")
        )
        q_dot = quaternion_rate_matrix(q) @ w
        q_ddot = quaternion_rate_matrix(q_dot) @ w
        self._filter.reset(np.r_[p, q], np.r_[v, q_dot], np.r_[np.zeros(3), q_ddot])
        self._target_given = None
        return self.target

    def _quaternion_reference(self, quaternion: object) -> np.ndarray:
        """Return the hemisphere-aligned unit target quaternion."""
        given = as_vector(quaternion, 4, "quaternion_r")
        if self._target_given is not None and np.array_equal(given, self._target_given):
            return self._target_used
        q_r = _unit_quaternion(given, "quaternion_r")
        if q_r @ self._filter.state.value[3:] < 0.0:
            q_r = -q_r
        self._target_given, self._target_used = given.copy(), q_r
        return q_r

    def step(self, position_r: object, quaternion_r: object, dt: float) -> PoseTarget:
        """Advance the filter by ``dt`` towards the pose set-point.

        Args:
            position_r: Position set-point :math:`p_d` [m] in the world frame. Shape (3,).
            quaternion_r: Attitude set-point, scalar first; normalised and sign-aligned
                (see the class docstring). Shape (4,).
            dt: Time step [s], positive.

        Returns:
            The smoothed pose target at the end of the step.

        Raises:
            InputShapeError: If a shape is wrong.
            NonFiniteError: If an entry is NaN or infinite.
            ParameterError: If ``dt`` is not positive or the quaternion is zero.
        """
        p_r = as_vector(position_r, 3, "position_r")
        q_r = self._quaternion_reference(quaternion_r)
        return self._pose_target(self._filter.step(np.r_[p_r, q_r], dt))

    @staticmethod
    def _pose_target(s: ReferenceState) -> PoseTarget:
        """Map the raw 7-dimensional filter state to a :class:`PoseTarget`."""
        quat = ReferenceState(s.value[3:], s.velocity[3:], s.acceleration[3:])
        q, q_dot, q_ddot = _unit_quaternion_derivatives(quat)
        T_pinv = quaternion_rate_pinv(q)
        omega = T_pinv @ q_dot
        omega_dot = T_pinv @ (q_ddot - quaternion_rate_matrix(q_dot) @ omega)
        return PoseTarget(s.value[:3], s.velocity[:3], s.acceleration[:3], q, omega, omega_dot)
