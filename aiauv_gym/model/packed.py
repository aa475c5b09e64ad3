"""Names of the entries of the packed model parameters ``pk``.

Every compiled model kernel takes the vehicle's parameters as one plain tuple of
arrays, ``pk`` (:func:`aiauv_gym.model.dynamics.pack_params`,
:attr:`aiauv_gym.model.AIAUV.packed_params`): a tuple rather than a NamedTuple because
numba types a plain tuple argument faster at every call (a few microseconds per call
on the hot path). Index it with these names, never with bare numbers: ``pk[AXES]``
(numba reads the module constants at compile time, so the generated code is the
same).
"""

from __future__ import annotations

LENGTHS = 0
"""Link lengths [m]. Shape (L,)."""
AXES = 1
"""Joint axes, unit vectors in the parent link frame. Shape (n, 3)."""
LINK_INERTIA = 2
"""Per-link spatial inertia about the link origin, rigid body plus added mass. Shape (L, 6, 6)."""
LINEAR_DAMPING = 3
"""Per-link linear damping coefficients. Shape (L, 6)."""
QUADRATIC_DAMPING = 4
"""Per-link quadratic damping coefficients. Shape (L, 6)."""
RESTORING_FORCE = 5
"""Per-link restoring force coefficient (rho V - m) g [N]. Shape (L,)."""
RESTORING_MOMENT = 6
"""Per-link restoring moment coefficient rho V g r_b - m g r_g [N m]. Shape (L, 3)."""
THRUSTER_LINKS = 7
"""Link of every thruster (int64). Shape (p,)."""
THRUSTER_WRENCHES = 8
"""Unit wrench of every thruster in its link frame, times its gain. Shape (p, 6)."""
ADDED_MASS = 9
"""Per-link added-mass matrices M_A,i (part of LINK_INERTIA). Shape (L, 6, 6)."""
CURRENT = 10
"""World-frame current velocity v_c [m/s], updated in place. Shape (3,)."""

NAMES = (
    "LENGTHS",
    "AXES",
    "LINK_INERTIA",
    "LINEAR_DAMPING",
    "QUADRATIC_DAMPING",
    "RESTORING_FORCE",
    "RESTORING_MOMENT",
    "THRUSTER_LINKS",
    "THRUSTER_WRENCHES",
    "ADDED_MASS",
    "CURRENT",
)
"""The entries' names, in their order in ``pk``."""
