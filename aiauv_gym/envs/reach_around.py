"""Reaching around an obstacle: ``aiauv_gym/AIAUVReachAround-v1`` (the detour task)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from aiauv_gym.control.context import ControlContext
from aiauv_gym.envs.base import EpisodeSpec, TargetPose
from aiauv_gym.envs.config import (
    DETOUR_GROUPS,
    DetourConfig,
    ReachEpisodeConfig,
    groups_of,
    resolve_keywords,
)
from aiauv_gym.envs.reach import AIAUVReachEnv, _norm
from aiauv_gym.errors import ConfigurationError

RADIUS_BLOCK = "obstacle_safety_radius"
"""The observation block this env adds: the obstacle's safety-ball radius [m]."""
SHAPINGS = ("path", "euclidean")
"""The distances the ``position`` and ``progress`` reward terms can measure."""
PASS_POINTS = 24
"""Pass points beside the wall of the ``"path"`` distance."""
PASS_CLEARANCE = 0.03
"""Clearance of the pass points from the balls' support distance [m]."""


class AIAUVReachAroundEnv(AIAUVReachEnv):
    r"""Reach a target behind a wall of three spheres: the straight approach is blocked.

    ## Description
    The vehicle, barriers, actions and rewards of
    :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`, with three spherical obstacles
    (three obstacle barriers) drawn as a wall across the straight line from the
    end-effector to the target. The spheres have one radius r; their centres lie on a
    circle of radius ``spread`` x R about the line (R = r + ``obstacle_margin``, the
    radius of each safety ball), in the plane normal to the line, at a random angle,
    so the balls overlap and every one of them covers the line. The end-effector
    starts ``start_gap`` in front of the wall and the target lies ``target_gap``
    behind it, at most ``target_offset`` off the line.

    Why a wall of three and not one sphere: a controller that descends the distance
    to the target under control barrier functions (a CLF-CBF QP, such as the
    thesis's hierarchical controller) has an equilibrium on the boundary of the safe
    set wherever the barrier's gradient opposes the goal direction (Reis, Aguiar,
    Tabuada 2021, "Control barrier function-based quadratic programs introduce
    undesirable asymptotically stable equilibria", IEEE L-CSS 5(2)). In front of one
    sphere that point is the sphere's farthest point from the target, a maximum of
    the distance along the boundary, so the controller slides off it and round
    (measured: the reference controller reached all targets behind a single sphere).
    The dimple where three overlapping balls meet is a local *minimum* of the distance
    along the boundary in every direction: the controller stalls there. A detour round
    the wall exists in every episode (``baselines.detour.DetourWaypointPolicy`` takes
    it through the certified safety filter); learning has to find it.

    ## Action Space
    As :class:`~aiauv_gym.envs.reach.AIAUVReachEnv` (``action_mode``; default
    ``"task"``).

    ## Observation Space
    The reach observation (same blocks, same order) with the three obstacles:
    ``obstacle_relative_position`` holds ``R_b^T (c_i - p_e)`` [m] for i = 1, 2, 3
    (9 entries: each centre relative to the end-effector, in the base frame),
    ``barrier_values`` the three obstacle barriers first (20 entries), and one block
    more after ``obstacle_relative_position``: ``obstacle_safety_radius``,
    r_i + ``obstacle_margin`` [m] for each obstacle (the radius of the ball the
    end-effector must stay out of; constant in an episode).
    ``Box(-bound, bound, (81,), float32)`` (87 in ``"task_rates"`` mode);
    ``observation_blocks`` selects blocks as in the reach task.

    ## Rewards, Cost, Episode End
    The reach task's terms (``info["cost"]`` when any of the 20 barriers is crossed;
    600 steps), except that with ``shaping="path"`` (the default) the ``position``
    and ``progress`` terms measure the **length of the way round the wall** instead
    of the straight distance to the target: ``d(p) = ||p - p_d||`` where the segment
    from the end-effector p to the target clears every safety ball, else
    ``min_k (||p - w_k|| + ||w_k - p_d||)`` over 24 pass points w_k beside the wall
    (in the plane through the obstacles' mean centre normal to the episode's
    start-to-target line, each at the balls' support distance in its direction plus
    :data:`PASS_CLEARANCE`), as navigation benchmarks shape with the geodesic
    distance. The straight distance has a local optimum at the dimple in front of
    the wall (where the QP controllers stall); the way round has none there. The
    ``precision``, ``attitude`` and ``success`` terms, the observation and
    ``info`` keep the straight error. ``shaping="euclidean"``: the reach task's
    terms unchanged (the first version's reward).

    ## Starting State
    As the reach task, redrawn until every barrier exceeds ``reset_margin``.
    ``reset(options=...)`` can fix ``"target"``, ``"obstacles"`` (three) and
    ``"state"`` (then the wall need not block the line).

    ## Arguments
    Every argument of :class:`~aiauv_gym.envs.reach.AIAUVReachEnv` except
    ``target_distance`` (this env places the target behind the wall) and
    ``obstacle_radius`` (given here), plus:

    Args:
        obstacle_radius: Range of the obstacles' radius r [m].
        spread: Range of the centres' distance from the line, as a fraction of
            R = r + ``obstacle_margin``; in (0, 1) so that every ball covers the line.
        start_gap: Range of the gap between the end-effector and the wall [m],
            along the line to the dimple where the balls meet (the clearance from
            the nearest ball is smaller; draws closer than ``reset_margin`` are
            redrawn); its lower end must exceed ``reset_margin``.
        target_gap: Range of the gap between the wall and the target [m], along the
            line from the dimple on the far side.
        target_offset: Largest distance of the target from the line [m]; below
            (1 - max spread) x min R so that the start-to-target segment crosses
            every ball.
        shaping: ``"path"`` or ``"euclidean"``: the distance of the ``position``
            and ``progress`` reward terms (see Rewards).
        detour: ``obstacle_radius`` ... ``shaping`` as one
            :class:`~aiauv_gym.envs.config.DetourConfig` (or dict).
        **kwargs: Passed to :class:`~aiauv_gym.envs.reach.AIAUVReachEnv`.

    Raises:
        ConfigurationError: For a bad range, an offset or spread that would let the
            line miss a ball, or ``target_distance`` given (this env does not use it).

    ## Version History
    * v1 (after 0.4.0): first version; ``shaping="path"`` made the default before
      any release (the first version's reward: ``shaping="euclidean"``).
    """

    N_OBSTACLES = 3

    def __init__(
        self,
        obstacle_radius: tuple[float, float] = (0.1, 0.15),
        spread: tuple[float, float] = (0.5, 0.7),
        start_gap: tuple[float, float] = (0.05, 0.15),
        target_gap: tuple[float, float] = (0.05, 0.15),
        target_offset: float = 0.02,
        shaping: str = "path",
        detour: DetourConfig | Mapping[str, Any] | None = None,
        **kwargs,
    ) -> None:
        kw = resolve_keywords(AIAUVReachAroundEnv.__init__, locals(), DETOUR_GROUPS)
        self._detour_kwargs = kw
        default_distance = ReachEpisodeConfig().target_distance
        episode = kwargs.get("episode")
        given = kwargs.get("target_distance", default_distance)
        if isinstance(episode, Mapping):
            if "obstacle_radius" in episode:
                raise ConfigurationError("give obstacle_radius flat or in detour=, not in episode=")
            given = episode.get("target_distance", given)
        elif isinstance(episode, ReachEpisodeConfig):
            given = episode.target_distance
            kwargs["episode"] = dataclasses.replace(episode, obstacle_radius=kw["obstacle_radius"])
        if tuple(given) != tuple(default_distance):
            raise ConfigurationError(
                "AIAUVReachAround places its target behind the wall (start_gap, "
                "target_gap); target_distance is not used"
            )
        radius = _range(kw["obstacle_radius"], "obstacle_radius")
        if radius[0] <= 0.0:
            raise ConfigurationError(f"obstacle_radius must be positive, got {radius}")
        self.spread = _range(kw["spread"], "spread")
        if not (0.0 < self.spread[0] and self.spread[1] < 1.0):
            raise ConfigurationError(f"spread must lie in (0, 1), got {self.spread}")
        self.start_gap = _range(kw["start_gap"], "start_gap")
        self.target_gap = _range(kw["target_gap"], "target_gap")
        self.target_offset = float(kw["target_offset"])
        if kw["shaping"] not in SHAPINGS:
            raise ConfigurationError(f"shaping must be one of {SHAPINGS}, got {kw['shaping']!r}")
        self.shaping = str(kw["shaping"])
        self._passes = np.zeros((0, 3))
        self._pass_to_target = np.zeros(0)
        self._centres = np.zeros((0, 3))
        self._radii = np.zeros(0)
        # the path distance of the position error array it was computed for (the env
        # replaces that array at every state update, never writes into it)
        self._path_of: np.ndarray | None = None
        self._path = 0.0
        self._radius_slice: slice | None = None
        super().__init__(obstacle_radius=radius, **kwargs)
        smallest = (1.0 - self.spread[1]) * (radius[0] + self.obstacle_margin)
        if not 0.0 <= self.target_offset < smallest:
            raise ConfigurationError(
                f"target_offset must be in [0, {smallest:.4g}) ((1 - max spread) x the "
                f"smallest safety radius) so that the start-to-target segment crosses "
                f"every ball, got {self.target_offset}"
            )
        if self.start_gap[0] <= self.reset_margin:
            raise ConfigurationError(
                f"start_gap {self.start_gap} must start above reset_margin={self.reset_margin}"
            )

    @property
    def config(self) -> dict[str, Any]:
        """The env's keyword groups, ``detour`` included."""
        return {**super().config, **groups_of(self._detour_kwargs, DETOUR_GROUPS)}

    # ---------------------------------------------------------- episodes
    def _wall(
        self, plane: np.ndarray, direction: np.ndarray, radius: float, spread: float, angle: float
    ) -> list[tuple[np.ndarray, float]]:
        """The three spheres (centre [m], radius [m]) about ``plane``, a point of the line.

        Their centres lie at ``spread`` x (radius + obstacle_margin) from the line, in
        the plane through ``plane`` normal to the unit vector ``direction``, 120 deg
        apart from the angle ``angle`` [rad] on.
        """
        lateral = spread * (radius + self.obstacle_margin)
        u, w = _normal_basis(direction)
        out = []
        for k in range(3):
            phi = angle + k * 2.0 * math.pi / 3.0
            out.append((plane + lateral * (math.cos(phi) * u + math.sin(phi) * w), radius))
        return out

    def _sample_episode(self) -> EpisodeSpec:
        rng = self.np_random
        x = self._sample_start_state(self.joint_noise, np.pi)
        start = self._ee_pose(x)
        direction = self._random_unit()
        radius = rng.uniform(*self.obstacle_radius)
        spread = rng.uniform(*self.spread)
        angle = rng.uniform(0.0, 2 * math.pi)
        ball = radius + self.obstacle_margin
        depth = math.sqrt(ball**2 - (spread * ball) ** 2)  # the dimples' distance from the plane
        plane = start.position + (rng.uniform(*self.start_gap) + depth) * direction
        obstacles = self._wall(plane, direction, radius, spread, angle)
        u, w = _normal_basis(direction)
        side = rng.uniform(0.0, 2 * math.pi)
        offset = rng.uniform(0.0, self.target_offset) * (math.cos(side) * u + math.sin(side) * w)
        target = TargetPose(
            plane + (depth + rng.uniform(*self.target_gap)) * direction + offset,
            self._rotate(start.quaternion, self.target_rotation),
        )
        return EpisodeSpec(x, target, obstacles)

    def _default_episode(self) -> EpisodeSpec:
        spec = super()._default_episode()
        centre, radius = spec.obstacles[0]
        obstacles = [(centre + np.array([0.0, 0.5 * k, 0.0]), radius) for k in range(3)]
        return spec._replace(obstacles=obstacles)

    # ------------------------------------------------------- reward shaping
    def _on_reset(self) -> None:
        self._centres = np.array([c for c, _ in self._obstacles])
        self._radii = self.safety_radii
        self._passes, self._pass_to_target = pass_points(
            self._ctx.ee_position, self._target.position, self._centres, self._radii
        )
        self._path_of = None
        super()._on_reset()

    def path_distance(self) -> float:
        """The reward's distance to the target [m] (``shaping``; see Rewards).

        ``"euclidean"``: ``||p_e - p_d||``; ``"path"``: the way round the wall.
        """
        err = self._pos_err
        if self.shaping == "euclidean":
            return _norm(err)
        if err is not self._path_of:  # once per state: the position and progress terms
            target = self._target.position
            self._path = detour_distance(
                target + err, target, self._centres, self._radii, self._passes, self._pass_to_target
            )
            self._path_of = err
        return self._path

    def _potential(self) -> float:
        if self.shaping == "euclidean":
            return super()._potential()
        err = self.path_distance() + self.attitude_weight * _norm(self._att_err)
        return -err / self.progress_scale

    def _reward_terms(self, u: np.ndarray, du: np.ndarray, terminated: bool) -> dict[str, float]:
        terms = super()._reward_terms(u, du, terminated)
        if self.shaping != "euclidean":
            terms["position"] = self.w_position * (
                1.0 - math.tanh(self.path_distance() / self.position_scale)
            )
        return terms

    # ------------------------------------------------------- observation
    def _observation_structure(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for name, size in super()._observation_structure().items():
            out[name] = size
            if name == "obstacle_relative_position":
                out[RADIUS_BLOCK] = self.N_OBSTACLES
        return out

    def _observation_bound(self) -> np.ndarray:
        bound = super()._observation_bound()
        start = 0
        for name, size in self.observation_structure.items():
            if name == RADIUS_BLOCK:
                bound[start : start + size] = self.obstacle_radius[1] + self.obstacle_margin + 1.0
            start += size
        return bound

    def _observation_at(
        self, ctx: ControlContext, h: np.ndarray, pos_err: np.ndarray, att_err: np.ndarray
    ) -> np.ndarray:
        obs = super()._observation_at(ctx, h, pos_err, att_err)
        if self._radius_slice is None:
            start = 0
            for name, size in self._full_structure.items():
                if name == RADIUS_BLOCK:
                    break
                start += size
            self._radius_slice = slice(start, start + self.N_OBSTACLES)
        # the base class has no entries for the radii: insert them where the layout says
        at = self._radius_slice.start
        return np.concatenate([obs[:at], self.safety_radii, obs[at:]])

    @property
    def safety_radii(self) -> np.ndarray:
        """Radii of the balls the end-effector must stay out of, r_i + obstacle_margin [m].

        Shape (3,).
        """
        return np.array([r + self.obstacle_margin for _, r in self._obstacles])


def pass_points(
    start: np.ndarray, target: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ``"path"`` shaping's pass points beside the balls, and their distance to the target.

    In the plane through the balls' mean centre normal to the line from ``start`` to
    ``target``, one point per direction n of :data:`PASS_POINTS` equally spaced ones,
    at ``max_i ((c_i - c) . n + R_i) +`` :data:`PASS_CLEARANCE` from the mean centre
    (outside every ball).

    Args:
        start: The end-effector's start [m]. Shape (3,).
        target: The target position [m]. Shape (3,).
        centres: Ball centres [m]. Shape (k, 3).
        radii: Safety radii [m]. Shape (k,).

    Returns:
        ``(points, to_target)``: shapes (PASS_POINTS, 3) [m] and (PASS_POINTS,) [m].
    """
    line = target - start
    length = float(np.linalg.norm(line))
    axis = line / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])
    u, w = _normal_basis(axis)
    centre = centres.mean(axis=0)
    rel = centres - centre
    phi = 2.0 * math.pi * np.arange(PASS_POINTS) / PASS_POINTS
    dirs = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w
    extent = np.max(dirs @ rel.T + radii, axis=1) + PASS_CLEARANCE
    points = centre + extent[:, None] * dirs
    return points, np.linalg.norm(points - target, axis=1)


def detour_distance(
    p: np.ndarray,
    target: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    passes: np.ndarray,
    pass_to_target: np.ndarray,
) -> float:
    """The way from ``p`` to ``target`` round the balls [m] (the ``"path"`` shaping).

    The straight distance where the segment clears every ball
    (:func:`segment_clears`), else the shortest way through one of the pass points
    (:func:`pass_points`).
    """
    if segment_clears(p, target, centres, radii):
        return _norm(target - p)
    return float(np.min(np.linalg.norm(passes - p, axis=1) + pass_to_target))


def segment_clears(
    start: np.ndarray, end: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> bool:
    """Whether the segment ``start`` -> ``end`` stays outside every ball.

    Args:
        start: Segment start [m]. Shape (3,).
        end: Segment end [m]. Shape (3,).
        centres: Ball centres [m]. Shape (k, 3).
        radii: Ball radii [m]. Shape (k,).
    """
    seg = end - start
    seg2 = float(seg @ seg)
    for c, r in zip(centres, radii, strict=True):
        s = 0.0 if seg2 == 0.0 else min(1.0, max(0.0, float((c - start) @ seg) / seg2))
        gap = start + s * seg - c
        if float(gap @ gap) < r * r:
            return False
    return True


def _normal_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors normal to the unit vector ``direction`` and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(direction, u)


def _range(value: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a (low, high) pair, got {value!r}") from exc
    if not (0.0 <= lo <= hi and math.isfinite(hi)):
        raise ConfigurationError(f"{name} must satisfy 0 <= low <= high < inf, got {value!r}")
    return lo, hi
