r"""End-effector attitude task by quaternion error, thesis (5.39)-(5.51).

The error quaternion is q~ = q_d (x) q_e* (5.40)-(5.41) and the task output its
vector part, y = s eps~ with s = sign(eta~) so that the task always turns toward the
nearer of the two equivalent quaternions (q and -q are the same attitude). The
derivatives are the exact ones of that product, with world-frame angular
velocities omega_d and omega_e:

.. math::
    \dot{\tilde\epsilon} = \tfrac12\big[\tilde\eta(\omega_d - \omega_e)
        - \tilde\epsilon \times (\omega_d + \omega_e)\big], \quad
    \dot{\tilde\eta} = -\tfrac12 \tilde\epsilon^T (\omega_d - \omega_e).

(The thesis's (5.43) writes ``- eps~ x (omega_d - omega_e)``; it agrees with the
above to first order near the set-point, the form here is exact for q~ = q_d (x) q_e*.)
Differentiating once more, with omega_e_dot = R_e (dJ_e/dt zeta + J_e zeta_dot)_omega,

.. math::
    \ddot{\tilde\epsilon} = -\tfrac12(\tilde\eta I + S(\tilde\epsilon))
        [0\;R_e] J_e \dot\zeta + d.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from aiauv_gym._validation import as_vector
from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.tasks.base import EqualityTask, TaskOutput
from aiauv_gym.errors import NonFiniteError
from aiauv_gym.model.rotations import attitude_error_quaternion, cross3, quat_to_rot, skew


class EndEffectorAttitudeTask(EqualityTask):
    """y = vector part of q_d (x) q_e*, relative degree 2 (dimensionless).

    The reference is the desired quaternion q_d (scalar first) and its body-frame
    angular velocity omega_d [rad/s] and acceleration [rad/s^2], as produced by
    :class:`~aiauv_gym.control.reference.PoseReference`.
    """

    def __init__(
        self,
        epsilon: float = 0.2,
        weight: float = 60.0,
        name: str = "ee_attitude",
        normalization: str = "sqrt",
    ):
        super().__init__(name, 3, 2, epsilon, weight, normalization)
        self.set_reference(np.array([1.0, 0.0, 0.0, 0.0]))

    def set_reference(
        self,
        quaternion: object,
        angular_velocity: object = None,
        angular_acceleration: object = None,
    ) -> None:
        """Desired attitude q_d and its body-frame angular velocity/acceleration."""
        q = as_vector(quaternion, 4, "quaternion")
        norm = np.linalg.norm(q)
        if norm < 1e-9:
            raise NonFiniteError("desired quaternion is zero")
        self.q_d = q / norm
        r_d = quat_to_rot(self.q_d)
        w = (
            np.zeros(3)
            if angular_velocity is None
            else as_vector(angular_velocity, 3, "angular_velocity")
        )
        dw = (
            np.zeros(3)
            if angular_acceleration is None
            else as_vector(angular_acceleration, 3, "angular_acceleration")
        )
        self.omega_d = r_d @ w  # world frame
        self.omega_dot_d = r_d @ dw

    def error_quaternion(self, ctx: ControlContext) -> np.ndarray:
        """q~ = q_d (x) q_e*, sign chosen with eta~ >= 0."""
        return attitude_error_quaternion(self.q_d, ctx.ee_rotation)

    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and second-derivative structure."""
        eps, eps_dot, jac, drift = _attitude_terms(
            self.q_d,
            ctx.ee_rotation,
            ctx.ee_twist,
            ctx.ee_jacobian,
            ctx.ee_bias_acc,
            self.omega_d,
            self.omega_dot_d,
        )
        return TaskOutput(eps, eps_dot, jac, drift)


@njit(cache=True, nogil=True)
def _attitude_terms(q_d, r_e, twist, jac_e, bias_e, w_d, dw_d):
    """(y, y_dot, J_y, d) of the attitude error; see the module docstring."""
    q_t = attitude_error_quaternion(q_d, r_e)
    eta, eps = q_t[0], q_t[1:].copy()
    w_e = r_e @ np.ascontiguousarray(twist[3:])
    s_eps = skew(eps)
    w_sum, w_diff = w_d + w_e, w_d - w_e
    eps_dot = 0.5 * (eta * w_diff - s_eps @ w_sum)
    eta_dot = -0.5 * (eps @ w_diff)
    gain = -0.5 * (eta * np.eye(3) + s_eps)
    jac = gain @ (r_e @ np.ascontiguousarray(jac_e[3:]))
    drift = 0.5 * (eta_dot * w_diff + eta * dw_d - cross3(eps_dot, w_sum) - s_eps @ dw_d)
    drift += gain @ (r_e @ np.ascontiguousarray(bias_e[3:]))
    return eps, eps_dot, jac, drift
