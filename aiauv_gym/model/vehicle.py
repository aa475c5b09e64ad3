"""The :class:`AIAUV` model: the public face of the kinematics and dynamics kernels.

State layout (n joints, Shape (13 + 2n,)):

====================  =========  ==========================================
slice                 symbol     meaning
====================  =========  ==========================================
``x[0:3]``            p          base position, NWU world frame [m]
``x[3:7]``            q          base attitude, unit quaternion (eta, eps)
``x[7:7+n]``          theta      joint angles [rad]
``x[7+n:10+n]``       v          base linear velocity, base frame [m/s]
``x[10+n:13+n]``      omega      base angular velocity, base frame [rad/s]
``x[13+n:13+2n]``     theta_dot  joint rates [rad/s]
====================  =========  ==========================================

xi = x[:7+n] is the configuration and zeta = x[7+n:] the generalised velocity.
Inputs u = (u_t, u_j): p thruster forces [N] then n joint torques [N m].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.errors import ConfigurationError, NonFiniteError
from aiauv_gym.model import dynamics as dyn
from aiauv_gym.model import integrators as integ
from aiauv_gym.model import kinematics as kin
from aiauv_gym.model import packed
from aiauv_gym.model.params import VehicleParams


class StateView(NamedTuple):
    """Named views into a state vector (no copies)."""

    p: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    theta_dot: np.ndarray


class DynamicsTerms(NamedTuple):
    """Everything a controller needs at one state, computed in one pass.

    Attributes:
        M: Mass matrix incl. added mass. Shape (6+n, 6+n).
        bias: C zeta + D zeta + g, so that M zeta_dot = B u - bias. Shape (6+n,).
        B: Actuator configuration matrix. Shape (6+n, p+n).
        zeta_drift: -M^-1 bias, the input-free generalised acceleration. Shape (6+n,).
        zeta_input: M^-1 B, so zeta_dot = zeta_drift + zeta_input u. Shape (6+n, p+n).
        link_jacobians: Body Jacobians J_i. Shape (L, 6, 6+n).
        link_poses: World poses H_i. Shape (L, 4, 4).
    """

    M: np.ndarray
    bias: np.ndarray
    B: np.ndarray
    zeta_drift: np.ndarray
    zeta_input: np.ndarray
    link_jacobians: np.ndarray
    link_poses: np.ndarray


class AIAUV:
    """Floating-base hydrodynamic multibody model of an articulated AUV (thesis Ch. 4).

    Args:
        params: Vehicle parameters; default :meth:`VehicleParams.eelume`.
        integrator: ``"rk4"`` (default) or ``"bs3"`` (the thesis's ode3).
        max_substep: Largest integration substep [s] used by :meth:`step`.
        current: Ocean current velocity, NWU world frame [m/s], irrotational and
            constant over each :meth:`step` (change it between steps with
            :meth:`set_current`); ``None`` means still water. Shape (3,).

    Example:
        >>> model = AIAUV()
        >>> x = model.initial_state(theta=[0.5, 0, 0.5, 0, 0.5, 0, 0.5, 0])
        >>> x_next = model.step(x, np.zeros(model.n_inputs), dt=0.05)
    """

    def __init__(
        self,
        params: VehicleParams | None = None,
        integrator: str = "rk4",
        max_substep: float = 0.01,
        current: object | None = None,
    ) -> None:
        self.params = VehicleParams.eelume() if params is None else params
        if integrator not in integ.INTEGRATORS:
            raise ConfigurationError(
                f"integrator must be one of {integ.INTEGRATORS}, got {integrator!r}"
            )
        if not (max_substep > 0 and math.isfinite(max_substep)):
            raise ConfigurationError(f"max_substep must be positive, got {max_substep}")
        self.integrator = integrator
        self.max_substep = float(max_substep)
        self._pk = dyn.pack_params(self.params)
        self._method = integ.INTEGRATORS.index(integrator)
        self._ee_offset = float(self.params.link_lengths[-1])
        self._memo: tuple | None = None
        if current is not None:
            self.set_current(current)

    # ------------------------------------------------------- compiled kernels
    @property
    def packed_params(self) -> tuple:
        """The packed parameters every compiled model kernel takes (the very object).

        A plain tuple of arrays (:func:`aiauv_gym.model.dynamics.pack_params`), entries
        named by the index constants of :mod:`aiauv_gym.model.dynamics`
        (``dyn.LENGTHS`` ... ``dyn.CURRENT``). Its current entry is updated in place by
        :meth:`set_current`; do not write to it otherwise.
        """
        return self._pk

    @property
    def integrator_index(self) -> int:
        """The kernels' code of :attr:`integrator`: 0 RK4, 1 BS3."""
        return self._method

    @property
    def ee_offset(self) -> float:
        """End-effector offset along the head link's x axis [m] (last link length)."""
        return self._ee_offset

    # ---------------------------------------------------------------- current
    @property
    def current(self) -> np.ndarray:
        """Ocean current velocity, NWU world frame [m/s], a copy. Shape (3,)."""
        return self._pk[dyn.CURRENT].copy()

    def set_current(self, velocity: object) -> None:
        """Set the ocean current [m/s] (world frame, shape (3,)) for later calls.

        Damping, added mass and its Coriolis terms act on the velocity relative to the
        water (:mod:`aiauv_gym.model.dynamics`). Zero is still water, bit for bit.

        Raises:
            InputShapeError: If ``velocity`` is not a 3-vector.
            NonFiniteError: If it has NaN or infinite entries.
        """
        self._pk[dyn.CURRENT][:] = as_vector(velocity, 3, "current velocity")
        self._memo = None

    # ----------------------------------------------------------------- sizes
    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return self.params.n_joints

    @property
    def n_links(self) -> int:
        """Number of links n + 1."""
        return self.params.n_links

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters p."""
        return self.params.n_thrusters

    @property
    def n_inputs(self) -> int:
        """Number of inputs m = p + n."""
        return self.n_thrusters + self.n_joints

    @property
    def n_dof(self) -> int:
        """Degrees of freedom 6 + n (length of zeta)."""
        return 6 + self.n_joints

    @property
    def n_state(self) -> int:
        """Length of the state vector 13 + 2n."""
        return 13 + 2 * self.n_joints

    @property
    def n_config(self) -> int:
        """Length of the configuration xi = (p, q, theta): 7 + n."""
        return 7 + self.n_joints

    # ----------------------------------------------------------- state tools
    def split_state(self, x: np.ndarray) -> StateView:
        """Named views (p, q, theta, v, omega, theta_dot) into a state vector."""
        n = self.n_joints
        return StateView(
            x[0:3], x[3:7], x[7 : 7 + n], x[7 + n : 10 + n], x[10 + n : 13 + n], x[13 + n :]
        )

    def initial_state(
        self,
        p: object = (0.0, 0.0, 0.0),
        q: object = (1.0, 0.0, 0.0, 0.0),
        theta: object | None = None,
        zeta: object | None = None,
    ) -> np.ndarray:
        """Assemble a state vector; zero joint angles and velocities by default."""
        n = self.n_joints
        theta = np.zeros(n) if theta is None else theta
        zeta = np.zeros(self.n_dof) if zeta is None else zeta
        x = np.concatenate(
            [
                as_vector(p, 3, "p"),
                as_vector(q, 4, "q"),
                as_vector(theta, n, "theta"),
                as_vector(zeta, self.n_dof, "zeta"),
            ]
        )
        return self.check_state(x)

    def check_state(self, x: object) -> np.ndarray:
        """Validate a state: shape (13+2n,), finite, non-zero quaternion. Returns float64 copy."""
        arr = as_vector(x, self.n_state, "state x")
        q = arr[3:7]
        norm = math.sqrt(float(q @ q))
        if norm < 1e-6:
            raise NonFiniteError(f"base quaternion x[3:7] is (near) zero: norm {norm:.3g}")
        return arr

    def _check_config(self, xi: object) -> np.ndarray:
        arr = as_vector(xi, self.n_config, "configuration xi")
        if np.linalg.norm(arr[3:7]) < 1e-6:
            raise NonFiniteError("base quaternion xi[3:7] is (near) zero")
        return arr

    def _theta(self, theta: object) -> np.ndarray:
        return as_vector(theta, self.n_joints, "theta")

    def _rots(self, theta: object) -> np.ndarray:
        return kin.joint_rotations(self._pk[packed.AXES], self._theta(theta))

    # ------------------------------------------------------------ kinematics
    def link_poses(self, xi: object) -> np.ndarray:
        """World poses H_i of every link frame (4.13)-(4.16). Shape (L, 4, 4).

        Args:
            xi: Configuration (p, q, theta). Shape (7+n,).
        """
        return self._link_poses(self._check_config(xi))

    def _link_poses(self, xi: np.ndarray) -> np.ndarray:
        """:meth:`link_poses` of a checked configuration (float64, shape (7+n,))."""
        q = xi[3:7] / np.linalg.norm(xi[3:7])
        rots = kin.joint_rotations(self._pk[packed.AXES], xi[7:])
        return kin.link_poses(self._pk[packed.LENGTHS], rots, xi[:3].copy(), q)

    def end_effector_pose(self, xi: object) -> np.ndarray:
        """World pose H_e = H_{n+1} A_e of the end-effector (4.27)-(4.28). Shape (4, 4)."""
        return self._end_effector_pose(self._check_config(xi))

    def _end_effector_pose(self, xi: np.ndarray) -> np.ndarray:
        """:meth:`end_effector_pose` of a checked configuration (float64, shape (7+n,))."""
        head = self._link_poses(xi)[-1]
        out = head.copy()
        out[:3, 3] += self._ee_offset * head[:3, 0]
        return out

    def link_jacobians(self, theta: object) -> np.ndarray:
        """Body Jacobians J_i, V_i = J_i zeta (4.41)-(4.43). Shape (L, 6, 6+n), rows [v; omega]."""
        return kin.link_jacobians(
            self._pk[packed.LENGTHS], self._pk[packed.AXES], self._rots(theta)
        )

    def link_jacobian_derivatives(self, theta: object, theta_dot: object) -> np.ndarray:
        """Time derivatives dJ_i/dt (4.44)-(4.45). Shape (L, 6, 6+n)."""
        rots = self._rots(theta)
        jac = kin.link_jacobians(self._pk[packed.LENGTHS], self._pk[packed.AXES], rots)
        rate = as_vector(theta_dot, self.n_joints, "theta_dot")
        return kin.link_jacobian_derivatives(
            self._pk[packed.LENGTHS], self._pk[packed.AXES], rots, jac, rate
        )

    def _ee_from_head(self, head: np.ndarray) -> np.ndarray:
        out = head.copy()
        out[1] += self._ee_offset * head[5]
        out[2] -= self._ee_offset * head[4]
        return out

    def end_effector_jacobian(self, theta: object) -> np.ndarray:
        """Body Jacobian of the end-effector J_e = Ad^-1(A_e) J_{n+1} (4.46). Shape (6, 6+n)."""
        return self._ee_from_head(self.link_jacobians(theta)[-1])

    def end_effector_jacobian_derivative(self, theta: object, theta_dot: object) -> np.ndarray:
        """dJ_e/dt = Ad^-1(A_e) dJ_{n+1}/dt (4.47). Shape (6, 6+n)."""
        return self._ee_from_head(self.link_jacobian_derivatives(theta, theta_dot)[-1])

    def link_twists(self, theta: object, zeta: object) -> tuple[np.ndarray, np.ndarray]:
        """Body twists V_i = J_i zeta and dJ_i/dt zeta of every link. Two arrays of shape (L, 6)."""
        z = as_vector(zeta, self.n_dof, "zeta")
        return kin.link_twists(
            self._pk[packed.LENGTHS], self._pk[packed.AXES], self._rots(theta), z
        )

    def kinematic_jacobian(self, q: object) -> np.ndarray:
        """J_xi(q) of (4.7)-(4.10): xi_dot = J_xi zeta. Shape (7+n, 6+n)."""
        quat = as_vector(q, 4, "q")
        norm = float(np.linalg.norm(quat))
        if norm < 1e-6:
            raise NonFiniteError(f"quaternion q is (near) zero: norm {norm:.3g}")
        quat = quat / norm
        out = np.zeros((self.n_config, self.n_dof))
        out[:3, :3] = kin.quat_to_rot(quat)
        out[3:7, 3:6] = kin.quat_rate_matrix(quat)
        out[7:, 6:] = np.eye(self.n_joints)
        return out

    # -------------------------------------------------------------- dynamics
    def mass_matrix(self, theta: object) -> np.ndarray:
        """M(theta) = sum_i J_i^T M_i J_i incl. added mass (4.56)-(4.59). Shape (6+n, 6+n)."""
        return dyn.mass_matrix(self.link_jacobians(theta), self._pk[packed.LINK_INERTIA])

    def coriolis_matrix(self, theta: object, zeta: object) -> np.ndarray:
        """C(theta, zeta) (4.60)-(4.61), with zeta^T (dM/dt - 2C) zeta = 0. Shape (6+n, 6+n)."""
        rots = self._rots(theta)
        z = as_vector(zeta, self.n_dof, "zeta")
        lengths, axes = self._pk[packed.LENGTHS], self._pk[packed.AXES]
        jac = kin.link_jacobians(lengths, axes, rots)
        djac = kin.link_jacobian_derivatives(lengths, axes, rots, jac, z[6:].copy())
        twist, _ = kin.link_twists(lengths, axes, rots, z)
        return dyn.coriolis_matrix(jac, djac, twist, self._pk[packed.LINK_INERTIA])

    def damping_matrix(self, theta: object, zeta: object) -> np.ndarray:
        """D(theta, zeta) = sum_i J_i^T D_i(V_i) J_i (4.62). Shape (6+n, 6+n).

        Like :meth:`coriolis_matrix`, in still water (V_i the absolute twist): pass the
        relative velocity to evaluate it in a current.
        """
        rots = self._rots(theta)
        z = as_vector(zeta, self.n_dof, "zeta")
        jac = kin.link_jacobians(self._pk[packed.LENGTHS], self._pk[packed.AXES], rots)
        twist, _ = kin.link_twists(self._pk[packed.LENGTHS], self._pk[packed.AXES], rots, z)
        return dyn.damping_matrix(
            jac, twist, self._pk[packed.LINEAR_DAMPING], self._pk[packed.QUADRATIC_DAMPING]
        )

    def restoring_forces(self, xi: object) -> np.ndarray:
        """Generalised gravity and buoyancy g(xi) (4.63)-(4.65), left-hand side. Shape (6+n,)."""
        xi = self._check_config(xi)
        x = np.concatenate([xi, np.zeros(self.n_dof)])
        return dyn.generalized_terms(x, self._pk)[1]  # at zeta = 0 the bias is g(xi) alone

    def actuator_matrix(self, theta: object) -> np.ndarray:
        """Actuator configuration matrix B(theta) (4.53)-(4.55). Shape (6+n, p+n).

        Thruster columns in [N] / [N m] per N of thrust, joint columns the identity.
        """
        return dyn.actuator_matrix(
            self.link_jacobians(theta),
            self._pk[packed.THRUSTER_LINKS],
            self._pk[packed.THRUSTER_WRENCHES],
        )

    def terms(self, x: object) -> DynamicsTerms:
        """Mass matrix, bias, B and the control-affine split at state x in one pass."""
        m, bias, b, drift, gain, jac, poses = dyn.control_terms(self.check_state(x), self._pk)
        return DynamicsTerms(m, bias, b, drift, gain, jac, poses)

    def control_affine(self, x: object) -> tuple[np.ndarray, np.ndarray]:
        """f(x) and g(x) of (4.50)-(4.52): x_dot = f(x) + g(x) u. Shapes (13+2n,), (13+2n, m)."""
        x = self.check_state(x)
        t = self.terms(x)
        f = np.concatenate([dyn.kinematic_rates(x, self.n_joints), t.zeta_drift])
        g = np.vstack([np.zeros((self.n_config, self.n_inputs)), t.zeta_input])
        return f, g

    def _check_input(self, u: object) -> np.ndarray:
        return as_vector(u, self.n_inputs, "input u")

    def dynamics(self, x: object, u: object) -> np.ndarray:
        """State derivative x_dot = f(x) + g(x) u (4.48)-(4.52). Shape (13+2n,)."""
        return dyn.state_derivative(self.check_state(x), self._check_input(u), self._pk)

    def step(self, x: object, u: object, dt: float) -> np.ndarray:
        """Advance x by dt [s] with u held constant, in ceil(dt / max_substep) substeps.

        The quaternion is renormalised after every substep. Returns a new array.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigurationError(f"dt must be positive and finite, got {dt}")
        n_sub = self.substeps(dt)
        x, u = self.check_state(x), self._check_input(u)
        memo, self._memo = self._memo, None
        if memo is not None and memo[:4] == (
            x.tobytes(),
            u.tobytes(),
            float(dt),
            (self._method, n_sub),
        ):
            return memo[4].copy()
        try:
            out = integ.integrate(x, u, float(dt), n_sub, self._method, self._pk)
        except np.linalg.LinAlgError as err:  # NaN reached the solve of a later substep
            raise _diverged(dt, n_sub) from err
        if not np.all(np.isfinite(out)):
            raise _diverged(dt, n_sub)
        return out

    def substeps(self, dt: float) -> int:
        """Number of substeps :meth:`step` takes over dt [s]: ceil(dt / max_substep)."""
        return max(1, math.ceil(dt / self.max_substep - 1e-9))

    def remember_step(self, x: np.ndarray, u: np.ndarray, dt: float, x_next: np.ndarray) -> None:
        """Let the next :meth:`step` from exactly ``(x, u, dt)`` return ``x_next``.

        For a caller that has already integrated this very model (its packed parameters,
        scheme and substeps) over that period: the safety filter's certificate predicts
        the env's next state bit for bit, so the env does not integrate the period a
        second time. One entry, used or dropped by the next :meth:`step` (whatever its
        arguments) and dropped by :meth:`set_current`; a step from any other state or
        input integrates as usual.

        Args:
            x: State the period starts from. Shape (13+2n,).
            u: Input held over the period. Shape (p+n,).
            dt: Period [s].
            x_next: This model's state after the period from x with u (finite).
        """
        x, u = self.check_state(x), self._check_input(u)
        x_next = self.check_state(x_next)
        key = (x.tobytes(), u.tobytes(), float(dt), (self._method, self.substeps(dt)))
        self._memo = (*key, x_next.copy())

    # ------------------------------------------------------------- energies
    def kinetic_energy(self, x: object) -> float:
        """Kinetic energy 0.5 zeta^T M zeta incl. the fluid's (added mass) [J]."""
        x = self.check_state(x)
        zeta = x[self.n_config :]
        return 0.5 * float(zeta @ self.mass_matrix(x[7 : self.n_config]) @ zeta)

    def momentum(self, x: object) -> tuple[np.ndarray, np.ndarray]:
        """Total linear momentum [kg m/s] and angular momentum about the world origin [kg m^2/s].

        Both in the world frame, from the generalised momentum M zeta (incl. added mass).
        """
        x = self.check_state(x)
        n_c = self.n_config
        h = self.mass_matrix(x[7:n_c]) @ x[n_c:]
        rot = kin.quat_to_rot(x[3:7] / np.linalg.norm(x[3:7]))
        linear = rot @ h[:3]
        return linear, rot @ h[3:6] + np.cross(x[:3], linear)


def _diverged(dt: float, n_sub: int) -> NonFiniteError:
    return NonFiniteError(
        f"integration diverged (non-finite state) over dt={dt} with {n_sub} substeps; "
        "reduce max_substep"
    )
