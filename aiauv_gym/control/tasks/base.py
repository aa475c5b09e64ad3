r"""Equality tasks: the common verbs every task shares.

An equality task is an output error y(x) of relative degree r (1 or 2) that the
controller drives to zero through a RES-CLF (thesis 2.4.1, 5.3.4). Each task
implements one method, :meth:`EqualityTask.output`, giving

* ``y`` and (for r = 2) ``y_dot``, the transverse state eta = (y, y_dot);
* ``jacobian`` J_y and ``drift`` d with ``y^(r) = J_y zeta_dot + d``.

From those the base class derives the input-output terms A, b of
``y^(r) = b + A u`` (3.55) and the CLF row handed to the QP (5.69)-(5.71).

Normalised CLF rows (default, a deviation from the thesis's literal (5.69)):
the row ``L_f V + L_g V u <= -gamma/eps V + delta`` is divided by ``sqrt(V)``
(floored at ``sqrt(value_floor)``). With W = sqrt(V) it reads

.. math:: \dot W \le -\tfrac{\gamma}{2\epsilon} W + \delta',

a condition on a norm-like function, so the slack delta' has the units of the error
per second and the penalty ``w delta'^2`` weighs a shortfall in convergence the same
at every error size. With the raw row the slack of a small error is tiny in
absolute terms (V is quadratic in the error), the penalty vanishes and the error
stalls at centimetres (measured in ``docs/controller.md``). The set of inputs that
meet the row with delta = 0 is unchanged. ``normalization="value"`` divides by V
instead (a relative decay rate, more aggressive at large errors) and
``normalization="none"`` gives the literal row.

Near zero error the ``"sqrt"`` row is a relay: ``L_g V / sqrt(V)`` has the size of
``dV/d(eta)/sqrt(V)``, which does not go to zero with the error, only its direction
changes, so the slack cost jumps with the error's direction. ``"smooth"`` divides
by ``sqrt(V + V0)`` (``value_offset`` V0, default 1e-6, an error of about 1 mm for
the end-effector position task): the ``"sqrt"`` row for errors well above V0, the
literal row scaled by ``1/sqrt(V0)`` near zero, smooth in between.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from aiauv_gym._validation import as_vector
from aiauv_gym.control.clf import RESCLF
from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.hierarchy import CLFRow
from aiauv_gym.errors import ParameterError

NORMALIZATIONS = ("sqrt", "smooth", "value", "none")


class TaskOutput(NamedTuple):
    """A task's error and its derivative structure at one state.

    Attributes:
        y: Error. Shape (k,).
        y_dot: Its time derivative (relative degree 2), else ``None``. Shape (k,).
        jacobian: J_y with ``y^(r) = J_y zeta_dot + drift``. Shape (k, 6+n).
        drift: The input-free rest of ``y^(r)``. Shape (k,).
    """

    y: np.ndarray
    y_dot: np.ndarray | None
    jacobian: np.ndarray
    drift: np.ndarray


class IOTerms(NamedTuple):
    """Input-output terms ``y^(r) = b + A u`` (3.55) with the task's eta."""

    A: np.ndarray
    b: np.ndarray
    eta: np.ndarray


class EqualityTask(ABC):
    """Base class of the equality tasks.

    Args:
        name: Label used in results and plots.
        dim: Output dimension k.
        relative_degree: 1 or 2.
        epsilon: RES-CLF rate parameter eps_i (5.66); smaller is faster.
        weight: Slack penalty w_i of the CLF row (Table 5.2).
        normalization: ``"sqrt"`` (default), ``"smooth"``, ``"value"`` or ``"none"``
            (see the module docstring).
        value_floor: Smallest V used in the ``"sqrt"`` and ``"value"`` normalisations.
        value_offset: V0 of the ``"smooth"`` normalisation (a public attribute that
            may be changed later).
    """

    def __init__(
        self,
        name: str,
        dim: int,
        relative_degree: int,
        epsilon: float,
        weight: float,
        normalization: str = "sqrt",
        value_floor: float = 1e-8,
        value_offset: float = 1e-6,
    ):
        if not weight > 0:
            raise ParameterError(f"task {name!r}: weight must be positive, got {weight}")
        self.name = name
        self.dim = dim
        self.relative_degree = relative_degree
        if not value_floor > 0:
            raise ParameterError(f"task {name!r}: value_floor must be positive, got {value_floor}")
        self.weight = float(weight)
        if normalization not in NORMALIZATIONS:
            raise ParameterError(
                f"task {name!r}: normalization must be one of {NORMALIZATIONS}, "
                f"got {normalization!r}"
            )
        self.normalization = normalization
        self.value_floor = float(value_floor)
        if not value_offset > 0:
            raise ParameterError(
                f"task {name!r}: value_offset must be positive, got {value_offset}"
            )
        self.value_offset = float(value_offset)
        self.clf = RESCLF(dim, relative_degree, epsilon)

    @abstractmethod
    def output(self, ctx: ControlContext) -> TaskOutput:
        """Error, derivative and ``y^(r) = J_y zeta_dot + d`` at the context's state."""

    def io_terms(self, ctx: ControlContext) -> IOTerms:
        """A(x), b(x) of ``y^(r) = b + A u`` and eta = (y, y_dot) (or y)."""
        out = self.output(ctx)
        A, b = ctx.input_output(out.jacobian, out.drift)
        eta = out.y if out.y_dot is None else np.concatenate([out.y, out.y_dot])
        return IOTerms(A, b, eta)

    def clf_row(self, ctx: ControlContext, io: IOTerms | None = None) -> CLFRow:
        """The relaxed RES-CLF row L_f V + L_g V u <= -gamma/eps V + delta (5.69)."""
        io = self.io_terms(ctx) if io is None else io
        a, rhs, v = self.clf.row_terms(io.eta, io.A, io.b)
        if self.normalization == "smooth":
            scale = 1.0 / math.sqrt(v + self.value_offset)
            a, rhs = a * scale, rhs * scale
        elif self.normalization != "none":
            v = max(v, self.value_floor)
            scale = 1.0 / (math.sqrt(v) if self.normalization == "sqrt" else v)
            a, rhs = a * scale, rhs * scale
        return CLFRow(a, rhs, self.weight, self.name)


class PositionTask(EqualityTask):
    """A 3-D position task of relative degree 2 with a translational reference.

    Subclasses implement :meth:`output` with ``self.p_d``, ``self.v_d``, ``self.a_d``.
    """

    def __init__(self, name: str, epsilon: float, weight: float, normalization: str = "sqrt"):
        super().__init__(name, 3, 2, epsilon, weight, normalization)
        self.set_reference(np.zeros(3))

    def set_reference(
        self, position: object, velocity: object = None, acceleration: object = None
    ) -> None:
        """Desired position p_d [m], velocity [m/s], acceleration [m/s^2], world frame."""
        self.p_d = as_vector(position, 3, "position")
        self.v_d = np.zeros(3) if velocity is None else as_vector(velocity, 3, "velocity")
        self.a_d = (
            np.zeros(3) if acceleration is None else as_vector(acceleration, 3, "acceleration")
        )
