"""What a safety filter needs from an env, written down and checked.

:class:`FilterableEnv` is the interface :class:`~aiauv_gym.wrappers.SafetyFilter`
(and its :class:`~aiauv_gym.wrappers.certificate.BackupCertifier`) use on the
*unwrapped* env; :func:`check_filterable` checks an env against it at construction
and names what is missing. Every :class:`~aiauv_gym.envs.base.AIAUVBaseEnv` satisfies
it. Besides these members, the env's ``step`` must report, in its ``info``, the keys
of :data:`STEP_INFO_KEYS` (``docs/api.md``).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.control.safe_set import SafeSet
from aiauv_gym.errors import ConfigurationError


@runtime_checkable
class FilterableEnv(Protocol):
    """The members of an unwrapped env that the safety filter reads or calls."""

    @property
    def plant_spec(self) -> PlantSpec:
        """The nominal plant (period, integration, parameters, box)."""

    @property
    def safe_set(self) -> SafeSet:
        """This episode's safe set (barriers, order, kinds, kernel arguments)."""

    @property
    def model(self) -> Any:
        """The nominal :class:`~aiauv_gym.model.AIAUV` (the projection's ECBF rows)."""

    @property
    def plant(self) -> Any:
        """The simulated model (handed the certificate's first period if it is the model)."""

    @property
    def state(self) -> np.ndarray:
        """The true state. Shape (29,)."""

    @property
    def feedback_state(self) -> np.ndarray:
        """The state the filter certifies from (true, or estimated). Shape (29,)."""

    @property
    def feedback_context(self) -> ControlContext:
        """The model quantities at :attr:`feedback_state`."""

    @property
    def last_input(self) -> np.ndarray:
        """The input applied at the previous step [N, N m]. Shape (15,)."""

    @property
    def disturbance_margins(self) -> dict[str, float]:
        """Certificate margins by kind that cover the env's known disturbance."""

    def scale_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(u_cmd, u)`` of an action, without stepping."""

    def set_next_input(self, u: np.ndarray) -> None:
        """Make the next step apply exactly ``u``."""


FILTER_ENV_MEMBERS = (
    "plant_spec",
    "safe_set",
    "model",
    "plant",
    "state",
    "feedback_state",
    "feedback_context",
    "last_input",
    "disturbance_margins",
    "scale_action",
    "set_next_input",
)
"""The members of :class:`FilterableEnv`."""

STEP_INFO_KEYS = ("applied_input", "barriers", "min_barrier", "cost")
"""``info`` keys the filter reads from the env's ``step``: the input applied [N, N m],
the barrier values by name, their minimum and the safe-RL cost."""


def _has(env: object, name: str) -> bool:
    """Whether ``env`` has ``name``, without evaluating a property."""
    return hasattr(type(env), name) or name in getattr(env, "__dict__", {})


def check_filterable(env: object, who: str = "SafetyFilter") -> FilterableEnv:
    """``env`` (unwrapped) if it has every member of :class:`FilterableEnv`.

    Raises:
        ConfigurationError: Naming the missing members, or a ``plant_spec`` /
            ``safe_set`` of the wrong type.
    """
    missing = [name for name in FILTER_ENV_MEMBERS if not _has(env, name)]
    if missing:
        raise ConfigurationError(
            f"{who} needs an AIAUV env (aiauv_gym.wrappers.interface.FilterableEnv); "
            f"{env!r} lacks {missing}"
        )
    for name, cls in (("plant_spec", PlantSpec), ("safe_set", SafeSet)):
        value = getattr(env, name)
        if not isinstance(value, cls):
            raise ConfigurationError(
                f"{who}: env.{name} must be a {cls.__name__}, got {type(value).__name__}"
            )
    return env  # type: ignore[return-value]


__all__ = ["FILTER_ENV_MEMBERS", "STEP_INFO_KEYS", "FilterableEnv", "check_filterable"]
