"""Vehicle parameters: geometry, mass, hydrodynamics, joints and thrusters.

All quantities are SI: lengths [m], volumes [m^3], masses [kg], inertias
[kg m^2], forces [N], torques [N m], angles [rad]. Vectors attached to a link
(centre of gravity, centre of buoyancy, thruster positions and directions) are
expressed in that link's frame, whose origin is the joint at the link's back end
(link 1: the tail end), with x along the link and z up when the vehicle is level.

The default vehicle is the Eelume-class AIAUV documented in ``docs/vehicle.md``
(data, frames and conventions): :meth:`VehicleParams.eelume`. The model follows
E. A. Basso, "Dynamic Task Priority Control of Articulated Intervention AUVs Using
Control Lyapunov and Control Barrier Function based Quadratic Programs", Master's
thesis, NTNU, 2019, Chapter 4. Derived quantities (masses of neutrally buoyant
links, inertias of solid cylinders, added mass of eq. (4.59), strip-theory damping)
are computed from the primary parameters, never typed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aiauv_gym.errors import ParameterError


def _frozen(value: object, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise ParameterError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} contains NaN or infinite entries")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class VehicleParams:
    """Parameters of an articulated AUV with ``n_links`` links and ``n_links - 1`` joints.

    Attributes:
        link_lengths: Length l_i of each link [m]. Shape (L,).
        link_volumes: Displaced volume V_i of each link [m^3]. Shape (L,).
        radius: Common link radius r [m] (added mass, damping, inertia).
        joint_axes: Unit rotation axis of joint i in the frame of link i. Shape (n, 3).
        joint_limits: Lower and upper limit of each joint [rad]. Shape (n, 2).
        thruster_links: 0-based index of the link each thruster sits on. Shape (p,).
        thruster_directions: Unit thrust direction in its link's frame. Shape (p, 3).
        thruster_positions: Point of attack in its link's frame [m]. Shape (p, 3).
        link_masses: Mass of each link [kg]; ``None`` means neutrally buoyant,
            m_i = rho V_i. Shape (L,).
        cg_offsets: Centre of gravity r_g,i in the link frame [m]; ``None`` means
            the midpoint (l_i/2, 0, 0). Shape (L, 3).
        cb_offsets: Centre of buoyancy r_b,i [m]; ``None`` means the midpoint.
        rho: Water density [kg/m^3].
        gravity: Gravitational acceleration g [m/s^2].
        added_mass_coefficient: C_a of eq. (4.59).
        surge_added_mass_fraction: Surge added mass as a fraction of the link's
            mass; alpha_i = fraction * m_i / (rho pi r^2 l_i).
        skin_friction_coefficient: C_f of the surge (and roll) damping.
        drag_coefficient: C_d of the cross-flow damping.
        linear_damping_fraction: D_lin = fraction * diag(d_quad) [per unit speed].
        added_mass: Include added mass M_A,i (and its Coriolis terms).
        damping: Include hydrodynamic damping D(theta, zeta).
        restoring: Include gravity and buoyancy g(xi).
        input_limit: Symmetric bound |u| <= input_limit on every input [N] / [N m].
        thruster_gains: Actual thrust per commanded N of each thruster (model mismatch:
            1 nominal, 0 a failed thruster); ``None`` means all 1. Shape (p,).
    """

    link_lengths: np.ndarray
    link_volumes: np.ndarray
    radius: float
    joint_axes: np.ndarray
    joint_limits: np.ndarray
    thruster_links: np.ndarray
    thruster_directions: np.ndarray
    thruster_positions: np.ndarray
    link_masses: np.ndarray | None = None
    cg_offsets: np.ndarray | None = None
    cb_offsets: np.ndarray | None = None
    rho: float = 1026.0
    gravity: float = 9.81
    added_mass_coefficient: float = 1.0
    surge_added_mass_fraction: float = 0.1
    skin_friction_coefficient: float = 0.03
    drag_coefficient: float = 1.0
    linear_damping_fraction: float = 0.1
    added_mass: bool = True
    damping: bool = True
    restoring: bool = True
    input_limit: float = 50.0
    thruster_gains: np.ndarray | None = None

    def __post_init__(self) -> None:
        lengths = _frozen(self.link_lengths, None, "link_lengths")
        if lengths.ndim != 1 or lengths.size < 2:
            raise ParameterError(f"link_lengths must be 1-D with >= 2 links, got {lengths.shape}")
        n_links = lengths.size
        n_joints = n_links - 1
        set_ = object.__setattr__
        set_(self, "link_lengths", lengths)
        set_(self, "link_volumes", _frozen(self.link_volumes, (n_links,), "link_volumes"))
        set_(self, "joint_axes", _frozen(self.joint_axes, (n_joints, 3), "joint_axes"))
        set_(self, "joint_limits", _frozen(self.joint_limits, (n_joints, 2), "joint_limits"))
        raw = np.asarray(self.thruster_links, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)):
            raise ParameterError(f"thruster_links must be integer link indices, got {raw}")
        links = raw.astype(np.int64)
        links.setflags(write=False)
        set_(self, "thruster_links", links)
        n_thr = links.size
        set_(
            self,
            "thruster_directions",
            _frozen(self.thruster_directions, (n_thr, 3), "thruster_directions"),
        )
        set_(
            self,
            "thruster_positions",
            _frozen(self.thruster_positions, (n_thr, 3), "thruster_positions"),
        )
        if self.link_masses is not None:
            set_(self, "link_masses", _frozen(self.link_masses, (n_links,), "link_masses"))
        if self.thruster_gains is not None:
            gains = _frozen(self.thruster_gains, (n_thr,), "thruster_gains")
            if np.any(gains < 0):
                raise ParameterError(f"thruster_gains must be >= 0, got {gains}")
            set_(self, "thruster_gains", gains)
        for name in ("cg_offsets", "cb_offsets"):
            if getattr(self, name) is not None:
                set_(self, name, _frozen(getattr(self, name), (n_links, 3), name))
        self._validate()

    # ------------------------------------------------- resolved mass layout
    @property
    def masses(self) -> np.ndarray:
        """Link masses m_i [kg]: ``link_masses``, or rho V_i (neutral buoyancy). Shape (L,)."""
        if self.link_masses is not None:
            return self.link_masses
        return self.rho * self.link_volumes

    def _midpoints(self) -> np.ndarray:
        out = np.zeros((self.n_links, 3))
        out[:, 0] = self.link_lengths / 2.0
        return out

    @property
    def centres_of_gravity(self) -> np.ndarray:
        """r_g,i in the link frame [m]: ``cg_offsets`` or the midpoint. Shape (L, 3)."""
        return self._midpoints() if self.cg_offsets is None else self.cg_offsets

    @property
    def centres_of_buoyancy(self) -> np.ndarray:
        """r_b,i in the link frame [m]: ``cb_offsets`` or the midpoint. Shape (L, 3)."""
        return self._midpoints() if self.cb_offsets is None else self.cb_offsets

    def _validate(self) -> None:
        positive = {
            "link_lengths": self.link_lengths,
            "masses": self.masses,
            "radius": np.array([self.radius]),
            "rho": np.array([self.rho]),
            "input_limit": np.array([self.input_limit]),
        }
        for name, arr in positive.items():
            if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ParameterError(f"{name} must be positive and finite, got {arr}")
        nonneg = {
            "link_volumes": self.link_volumes,
            "gravity": np.array([self.gravity]),
            "added_mass_coefficient": np.array([self.added_mass_coefficient]),
            "surge_added_mass_fraction": np.array([self.surge_added_mass_fraction]),
            "skin_friction_coefficient": np.array([self.skin_friction_coefficient]),
            "drag_coefficient": np.array([self.drag_coefficient]),
            "linear_damping_fraction": np.array([self.linear_damping_fraction]),
        }
        for name, arr in nonneg.items():
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(f"{name} must be non-negative and finite, got {arr}")
        for name in ("joint_axes", "thruster_directions"):
            norms = np.linalg.norm(getattr(self, name), axis=1)
            if np.any(np.abs(norms - 1.0) > 1e-9):
                raise ParameterError(f"every row of {name} must be a unit vector, norms {norms}")
        if np.any(self.joint_limits[:, 0] >= self.joint_limits[:, 1]):
            raise ParameterError(f"joint_limits need lower < upper, got {self.joint_limits}")
        bad = (self.thruster_links < 0) | (self.thruster_links >= self.n_links)
        if np.any(bad):
            raise ParameterError(
                f"thruster_links must index links 0..{self.n_links - 1}, got {self.thruster_links}"
            )

    # ------------------------------------------------------------------ sizes
    @property
    def n_links(self) -> int:
        """Number of links L = n + 1."""
        return int(self.link_lengths.size)

    @property
    def n_joints(self) -> int:
        """Number of revolute joints n."""
        return self.n_links - 1

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters p."""
        return int(self.thruster_links.size)

    # -------------------------------------------------------- derived inertia
    @property
    def rigid_inertias_cg(self) -> np.ndarray:
        """Rotational inertia of each link about its CG, solid cylinder along x [kg m^2].

        I_xx = m r^2 / 2, I_yy = I_zz = m (3 r^2 + l^2) / 12. Shape (L, 3, 3).
        """
        m, r, ell = self.masses, self.radius, self.link_lengths
        out = np.zeros((self.n_links, 3, 3))
        out[:, 0, 0] = m * r**2 / 2.0
        out[:, 1, 1] = out[:, 2, 2] = m * (3.0 * r**2 + ell**2) / 12.0
        return out

    @property
    def rigid_mass_matrices(self) -> np.ndarray:
        r"""Rigid-body spatial inertia M_R,i about the link origin, eq. (4.58). Shape (L, 6, 6).

        .. math:: M_{R,i} = \begin{bmatrix} m I & -m S(r_g) \\ m S(r_g) &
            I_{cg} - m S(r_g)^2 \end{bmatrix}
        """
        out = np.zeros((self.n_links, 6, 6))
        for i, (m, rg, icg) in enumerate(
            zip(self.masses, self.centres_of_gravity, self.rigid_inertias_cg, strict=True)
        ):
            s = skew(rg)
            out[i, :3, :3] = m * np.eye(3)
            out[i, :3, 3:] = -m * s
            out[i, 3:, :3] = m * s
            out[i, 3:, 3:] = icg - m * s @ s
        return out

    @property
    def added_mass_matrices(self) -> np.ndarray:
        """Added mass M_A,i of a slender cylinder about the link origin (4.59). Shape (L, 6, 6).

        Zero when ``added_mass`` is off.
        """
        out = np.zeros((self.n_links, 6, 6))
        if not self.added_mass:
            return out
        r = self.radius
        for i, (ell, m) in enumerate(zip(self.link_lengths, self.masses, strict=True)):
            base = self.rho * np.pi * r**2 * ell
            alpha = self.surge_added_mass_fraction * m / base
            a = np.zeros((6, 6))
            a[0, 0] = alpha
            a[1, 1] = a[2, 2] = 1.0
            a[1, 5] = a[5, 1] = ell / 2.0
            a[2, 4] = a[4, 2] = -ell / 2.0
            a[4, 4] = a[5, 5] = ell**2 / 3.0
            out[i] = base * self.added_mass_coefficient * a
        return out

    @property
    def link_mass_matrices(self) -> np.ndarray:
        """Total spatial inertia M_i = M_R,i + M_A,i, eq. (4.57). Shape (L, 6, 6)."""
        return self.rigid_mass_matrices + self.added_mass_matrices

    # -------------------------------------------------------------- damping
    @property
    def quadratic_damping(self) -> np.ndarray:
        """Quadratic damping coefficients d_quad per link, order (x, y, z, roll, pitch, yaw).

        Strip theory for a cylinder (docs/vehicle.md): surge 0.5 rho C_f (2 pi r l) [kg/m],
        sway/heave 0.5 rho C_d (2 r l) [kg/m], pitch/yaw about the link origin
        rho C_d r l^4 / 4 [kg m^2], no roll term. Zero when ``damping`` is off.
        Shape (L, 6).
        """
        out = np.zeros((self.n_links, 6))
        if not self.damping:
            return out
        r, ell, rho = self.radius, self.link_lengths, self.rho
        out[:, 0] = 0.5 * rho * self.skin_friction_coefficient * 2.0 * np.pi * r * ell
        out[:, 1] = out[:, 2] = 0.5 * rho * self.drag_coefficient * 2.0 * r * ell
        out[:, 4] = out[:, 5] = rho * self.drag_coefficient * r * ell**4 / 4.0
        return out

    @property
    def linear_damping(self) -> np.ndarray:
        """Linear (low-speed) damping per link, same order as :attr:`quadratic_damping`.

        D_lin = fraction * d_quad, plus a roll term fraction * 0.5 rho C_f (2 pi r l) r^2.
        Translation-rotation couplings are neglected. Shape (L, 6).
        """
        out = self.linear_damping_fraction * self.quadratic_damping
        if self.damping:
            r, ell = self.radius, self.link_lengths
            skin = 0.5 * self.rho * self.skin_friction_coefficient * 2.0 * np.pi * r * ell
            out[:, 3] = self.linear_damping_fraction * skin * r**2
        return out

    # ------------------------------------------------------------- thrusters
    @property
    def thruster_wrenches(self) -> np.ndarray:
        """Unit-thrust wrench (beta, r x beta) of each thruster in its link frame, eq. (4.54).

        Multiplied by :attr:`thruster_gains` when they are given. Shape (p, 6).
        """
        d, r = self.thruster_directions, self.thruster_positions
        out = np.hstack([d, np.cross(r, d)])
        if self.thruster_gains is not None:
            out = out * self.thruster_gains[:, None]
        return out

    def with_(self, **changes: object) -> VehicleParams:
        """Return a copy with some fields changed (e.g. ``damping=False``)."""
        return replace(self, **changes)

    def perturbed(
        self,
        mass: float | np.ndarray = 1.0,
        added_mass: float = 1.0,
        damping: float = 1.0,
        thruster_gains: float | np.ndarray = 1.0,
        failed_thrusters: tuple[int, ...] | list[int] = (),
        neutral_buoyancy: bool = True,
    ) -> VehicleParams:
        """A copy with scaled hydrodynamic and actuator parameters (a mismatched plant).

        Args:
            mass: Factor on every link mass (a scalar or one per link). With
                ``neutral_buoyancy`` the displaced volumes scale alike, so buoyancy still
                balances weight (inertia mismatch); otherwise only the masses change
                (a payload: the vehicle gets heavier or lighter than the water it
                displaces).
            added_mass: Factor on the added-mass coefficient C_a (every added-mass term).
            damping: Factor on the skin-friction and drag coefficients (every damping term).
            thruster_gains: Factor on each thruster's thrust (a scalar or one per
                thruster), multiplying the present :attr:`thruster_gains`.
            failed_thrusters: Indices of thrusters that produce no thrust (gain 0).
            neutral_buoyancy: Scale the volumes with the masses (see ``mass``).

        Raises:
            ParameterError: For negative or non-finite factors or bad thruster indices.
        """
        factors = {"added_mass": added_mass, "damping": damping}
        for name, value in factors.items():
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"{name} factor must be finite and >= 0, got {value}")
        m_scale = np.broadcast_to(np.asarray(mass, dtype=np.float64), (self.n_links,))
        if not np.all(np.isfinite(m_scale)) or np.any(m_scale <= 0):
            raise ParameterError(f"mass factor must be positive and finite, got {mass}")
        gains = np.array(
            np.broadcast_to(np.asarray(thruster_gains, dtype=np.float64), (self.n_thrusters,))
        )
        if self.thruster_gains is not None:
            gains = gains * self.thruster_gains
        for k in failed_thrusters:
            if not 0 <= int(k) < self.n_thrusters:
                raise ParameterError(f"failed thruster index {k} outside 0..{self.n_thrusters - 1}")
            gains[int(k)] = 0.0
        changes: dict = {
            "added_mass_coefficient": self.added_mass_coefficient * float(added_mass),
            "skin_friction_coefficient": self.skin_friction_coefficient * float(damping),
            "drag_coefficient": self.drag_coefficient * float(damping),
            "thruster_gains": gains,
        }
        if neutral_buoyancy:
            changes["link_volumes"] = self.link_volumes * m_scale
            if self.link_masses is not None:
                changes["link_masses"] = self.link_masses * m_scale
        else:
            changes["link_masses"] = self.masses * m_scale
        return replace(self, **changes)

    # --------------------------------------------------------- constructors
    @classmethod
    def eelume(cls, **overrides: object) -> VehicleParams:
        """The default 9-link, 8-joint, 7-thruster vehicle of docs/vehicle.md.

        Odd joints (1, 3, 5, 7) rotate about z, even joints about y, limits
        +-60 deg. Keyword arguments override any field.
        """
        lengths = [0.620, 0.104, 0.584, 0.104, 0.726, 0.104, 0.584, 0.104, 0.370]
        volumes = np.array([14.3, 6.0, 12.7, 6.0, 9.8, 6.0, 12.7, 6.0, 7.8]) * 1e-3
        axes = [[0.0, 0.0, 1.0] if j % 2 == 0 else [0.0, 1.0, 0.0] for j in range(8)]
        limit = np.deg2rad(60.0)
        ex, ey, ez = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
        thrusters = [  # (link number as in docs/vehicle.md, direction, x position)
            (3, ez, 0.237),
            (3, ey, 0.347),
            (5, ex, 0.278),
            (5, ey, 0.383),
            (5, ez, 0.488),
            (7, ey, 0.237),
            (7, ez, 0.347),
        ]
        kwargs: dict = dict(
            link_lengths=lengths,
            link_volumes=volumes,
            radius=0.085,
            joint_axes=axes,
            joint_limits=[[-limit, limit]] * 8,
            thruster_links=[t[0] - 1 for t in thrusters],
            thruster_directions=[t[1] for t in thrusters],
            thruster_positions=[[t[2], 0.0, 0.0] for t in thrusters],
        )
        kwargs.update(overrides)
        return cls(**kwargs)

    @classmethod
    def three_link(cls, **overrides: object) -> VehicleParams:
        """A small 3-link, 2-joint, 2-thruster vehicle (yaw then pitch joint) for tests and demos.

        Thrusters: one sway (+y) thruster on the middle link, one heave (+z) on the head.
        """
        kwargs: dict = dict(
            link_lengths=[0.6, 0.5, 0.4],
            link_volumes=np.array([13.0, 11.0, 9.0]) * 1e-3,
            radius=0.085,
            joint_axes=[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
            joint_limits=[[-np.deg2rad(60.0), np.deg2rad(60.0)]] * 2,
            thruster_links=[1, 2],
            thruster_directions=[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            thruster_positions=[[0.25, 0.0, 0.0], [0.2, 0.0, 0.0]],
        )
        kwargs.update(overrides)
        return cls(**kwargs)

    @classmethod
    def chain(cls, n_joints: int, **overrides: object) -> VehicleParams:
        """A uniform chain with ``n_joints`` alternating z/y joints (benchmarks, scaling studies).

        Links of 0.4 m; a thruster triple (x, y, z) on every third link from the second on.
        """
        if n_joints < 1:
            raise ParameterError(f"n_joints must be >= 1, got {n_joints}")
        n_links = n_joints + 1
        links, dirs = [], []
        for k in range(1, n_links, 3):
            for d in np.eye(3):
                links.append(k)
                dirs.append(d)
        kwargs: dict = dict(
            link_lengths=[0.4] * n_links,
            link_volumes=[0.4 * np.pi * 0.085**2] * n_links,
            radius=0.085,
            joint_axes=[
                [0.0, 0.0, 1.0] if j % 2 == 0 else [0.0, 1.0, 0.0] for j in range(n_joints)
            ],
            joint_limits=[[-np.deg2rad(60.0), np.deg2rad(60.0)]] * n_joints,
            thruster_links=links,
            thruster_directions=dirs,
            thruster_positions=[[0.2, 0.0, 0.0]] * len(links),
        )
        kwargs.update(overrides)
        return cls(**kwargs)


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix S(v) with S(v) w = v x w. Shape (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
