"""Small config objects that group the AIAUV envs' keywords.

Each group is a frozen dataclass whose fields are env keywords with the same names,
meaning and defaults. ``gym.make(id, safety=SafetyConfig(sigma_min=0.2))`` and
``gym.make(id, sigma_min=0.2)`` build the same env; a group may also be a dict. Giving
the same keyword both ways with different values raises
:class:`~aiauv_gym.errors.ConfigurationError`. ``env.config`` returns the groups of a
built env (its effective values).

=================  =================================================================
group keyword      fields
=================  =================================================================
``safety``         :class:`SafetyConfig`: barriers, reset margin, cost, termination
``domain``         :class:`DomainConfig`: the valid domain
``task_mode``      :class:`TaskModeConfig`: the task action modes' QP and steps
``ocean``          :class:`OceanConfig`: current, plant mismatch, sensor noise
``reward``         :class:`ReachRewardConfig`: the reach task's reward terms
``episode``        :class:`ReachEpisodeConfig`: the reach task's episode draws
``detour``         :class:`DetourConfig`: the detour task's obstacle and target draws
=================  =================================================================
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from aiauv_gym.errors import ConfigurationError


@dataclass(frozen=True)
class SafetyConfig:
    """Barriers, reset, cost and termination (see :class:`~aiauv_gym.envs.base.AIAUVBaseEnv`)."""

    sigma_min: float = 0.1
    obstacle_margin: float = 0.02
    reset_margin: float = 0.02
    terminate_on_violation: bool = False
    cost_type: str = "indicator"


@dataclass(frozen=True)
class DomainConfig:
    """The valid domain: joint angles [rad], speeds [m/s, rad/s], distance [m]."""

    max_joint_angle: float = 2.0
    max_speed: float = 20.0
    max_distance: float = 20.0


@dataclass(frozen=True)
class TaskModeConfig:
    """The ``"task"`` and ``"task_rates"`` action modes: steps, barriers, leash, penalty."""

    task_position_step: float | None = None
    task_attitude_step: float | None = None
    task_barriers: bool = True
    task_leash: tuple[float, float] = (0.1, 0.2)
    correction_penalty: float = 0.1


@dataclass(frozen=True)
class OceanConfig:
    """Current, plant mismatch, observation noise, randomisation, feedback state."""

    current: Any = None
    plant_params: Any = None
    observation_noise: Any = None
    randomization: Any = None
    feedback: str = "true"


@dataclass(frozen=True)
class ReachRewardConfig:
    """The reach task's reward weights, scales and success tolerances."""

    w_position: float = 1.0
    position_scale: float = 0.5
    w_precision: float = 1.0
    precision_scale: float = 0.05
    w_attitude: float = 0.5
    attitude_scale: float = 0.1
    w_progress: float = 1.0
    progress_scale: float = 0.025
    progress_gamma: float = 1.0
    attitude_weight: float = 0.5
    w_effort: float = 0.1
    w_rate: float = 0.1
    w_success: float = 1.0
    success_tolerance: float = 0.05
    attitude_tolerance: float = 0.1


@dataclass(frozen=True)
class ReachEpisodeConfig:
    """The reach task's draws: target distance [m] and rotation [rad], obstacle, joints."""

    target_distance: tuple[float, float] = (0.3, 0.8)
    target_rotation: float = 0.3
    obstacle_radius: tuple[float, float] = (0.08, 0.15)
    joint_noise: float = 0.15


@dataclass(frozen=True)
class DetourConfig:
    """The detour task's draws (:class:`~aiauv_gym.envs.reach_around.AIAUVReachAroundEnv`).

    Three spheres of radius ``obstacle_radius`` [m] form a wall across the
    start-to-target line: their centres lie on a circle of radius ``spread`` x R
    (R = radius + ``obstacle_margin``, the safety ball) about the line, in the plane
    normal to it, so the balls overlap and cover the line. The end-effector starts
    ``start_gap`` [m] in front of the wall (at the dimple where the three balls
    meet), the target lies ``target_gap`` [m] behind it, at most ``target_offset``
    [m] off the line. Both gaps are measured along the line, from the dimples where
    it enters and leaves the wall (the clearance from the nearest ball is smaller).
    ``shaping``: the distance that the ``position`` and ``progress`` reward terms
    measure, ``"path"`` (the length of the way round the wall, as navigation
    benchmarks shape with the geodesic distance) or ``"euclidean"`` (the straight
    distance, as the reach task; the detour's first version).
    """

    obstacle_radius: tuple[float, float] = (0.1, 0.15)
    spread: tuple[float, float] = (0.5, 0.7)
    start_gap: tuple[float, float] = (0.05, 0.15)
    target_gap: tuple[float, float] = (0.05, 0.15)
    target_offset: float = 0.02
    shaping: str = "path"


BASE_GROUPS: dict[str, type] = {
    "safety": SafetyConfig,
    "domain": DomainConfig,
    "task_mode": TaskModeConfig,
    "ocean": OceanConfig,
}
"""Groups of :class:`~aiauv_gym.envs.base.AIAUVBaseEnv`'s keywords."""
REACH_GROUPS: dict[str, type] = {"reward": ReachRewardConfig, "episode": ReachEpisodeConfig}
"""Groups of :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`'s own keywords."""
DETOUR_GROUPS: dict[str, type] = {"detour": DetourConfig}
"""Groups of :class:`~aiauv_gym.envs.reach_around.AIAUVReachAroundEnv`'s own keywords."""


def group_values(name: str, cls: type, group: Any) -> dict[str, Any]:
    """The fields of one group (a ``cls`` instance or a dict of its fields).

    Raises:
        ConfigurationError: For a group of the wrong type or with unknown fields.
    """
    fields = [f.name for f in dataclasses.fields(cls)]
    if isinstance(group, cls):
        return {f: getattr(group, f) for f in fields}
    if isinstance(group, Mapping):
        unknown = set(group) - set(fields)
        if unknown:
            raise ConfigurationError(
                f"{name}= has unknown fields {sorted(unknown)}; {cls.__name__} has {fields}"
            )
        return dict(group)
    raise ConfigurationError(
        f"{name}= takes a {cls.__name__} or a dict, got {type(group).__name__}"
    )


def resolve_keywords(
    func: Any, local_vars: Mapping[str, Any], groups: Mapping[str, type]
) -> dict[str, Any]:
    """The flat keywords of ``func`` (an ``__init__``) with its group keywords expanded.

    A field of a given group replaces the flat keyword of the same name; a flat
    keyword that was also given (differs from its default) must agree with it.

    Args:
        func: The function whose signature holds the flat and group keywords.
        local_vars: Its ``locals()`` at entry.
        groups: Group keyword -> config class.

    Raises:
        ConfigurationError: For a bad group, or a keyword given flat and in its group
            with different values.
    """
    params = inspect.signature(func).parameters
    out, defaults = {}, {}
    for name, p in params.items():
        if name == "self" or name in groups or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        out[name], defaults[name] = local_vars[name], p.default
    for name, cls in groups.items():
        group = local_vars.get(name)
        if group is None:
            continue
        for key, value in group_values(name, cls, group).items():
            if not _same(out[key], defaults[key]) and not _same(out[key], value):
                raise ConfigurationError(
                    f"{key} is given twice with different values: {out[key]!r} and "
                    f"{name}.{key}={value!r}"
                )
            out[key] = value
    return out


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a is b or a == b)
    except (TypeError, ValueError):  # arrays and other objects without a truth value
        return False


def groups_of(values: Mapping[str, Any], groups: Mapping[str, type]) -> dict[str, Any]:
    """The config objects of the effective keyword ``values``."""
    return {
        name: cls(**{f.name: values[f.name] for f in dataclasses.fields(cls)})
        for name, cls in groups.items()
    }


__all__ = [
    "BASE_GROUPS",
    "DETOUR_GROUPS",
    "REACH_GROUPS",
    "DetourConfig",
    "DomainConfig",
    "OceanConfig",
    "ReachEpisodeConfig",
    "ReachRewardConfig",
    "SafetyConfig",
    "TaskModeConfig",
    "group_values",
    "groups_of",
    "resolve_keywords",
]
