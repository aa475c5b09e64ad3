"""Exceptions raised by aiauv_gym.

Every error the package raises on purpose derives from :class:`AIAUVError`, so
``except AIAUVError`` catches them all; the narrow subclasses say what went
wrong. They also derive from the matching built-in (``ValueError``) so code that
already catches those keeps working.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class AIAUVError(Exception):
    """Base class of every exception raised by aiauv_gym."""


class ParameterError(AIAUVError, ValueError):
    """Vehicle or controller parameters are invalid (negative mass, bad axis, ...)."""


class InputShapeError(AIAUVError, ValueError):
    """An array argument has the wrong shape."""


class NonFiniteError(AIAUVError, ValueError):
    """An array argument contains NaN or infinity."""


class ConfigurationError(AIAUVError, ValueError):
    """A controller, scenario or environment set-up is inconsistent or infeasible."""


class QPError(AIAUVError, RuntimeError):
    """A quadratic program failed and no fallback was allowed.

    Attributes:
        status: The solver's status string.
        data: Free-form data about the failed problem (level, matrices, ...).
    """

    def __init__(self, message: str, status: str, data: dict[str, Any] | None = None):
        super().__init__(f"{message} (solver status: {status})")
        self.status = status
        self.data = data or {}


def check_choice(name: str, value: Any, choices: Sequence[Any]) -> None:
    """Raise :class:`ConfigurationError` unless ``value`` is one of ``choices``.

    Args:
        name: The option's name, for the message.
        value: The value given.
        choices: The values allowed.

    Raises:
        ConfigurationError: ``"<name> must be one of <choices>, got <value>"``.
    """
    if value not in choices:
        raise ConfigurationError(f"{name} must be one of {choices}, got {value!r}")
