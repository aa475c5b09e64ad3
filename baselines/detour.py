"""A hand-made detour for ``aiauv_gym/AIAUVReachAround-v1``: set-points through waypoints.

:class:`DetourWaypointPolicy` shows that the detour task can be solved safely where
the reference CLF-ECBF QP controller stalls in front of the wall
(:class:`~aiauv_gym.envs.reach_around.AIAUVReachAroundEnv`): in ``"task"`` mode it
moves the end-effector set-point towards a waypoint beside the obstacles, then a
waypoint behind them, then the target. The task-mode QP tracks the set-points and
:class:`~aiauv_gym.wrappers.SafetyFilter` (around the env) certifies every input,
so the policy needs no safety of its own.

Waypoints (world frame, fixed at the episode's first step): with u the unit vector
from the start end-effector position to the target, c the mean of the obstacle
centres and n the unit vector normal to u along which the obstacles reach least far
(``extent(n) = max_i ((c_i - c) . n + R_i)``, R_i the safety radius r_i +
``obstacle_margin``, searched over ``n_directions`` directions),

* ``w_1 = c + f u + (extent(n) + clearance) n`` with ``f = min_i ((c_i - c) . u) -
  R_max - clearance`` (in front of the obstacles, beside them),
* ``w_2 = c + b u + (extent(n) + clearance) n`` with ``b = max_i ((c_i - c) . u) +
  R_max + clearance`` (behind them), then the target.

A waypoint is passed when the end-effector is within ``tolerance`` of it, or as soon
as the straight segment from the end-effector to the target clears every safety ball
by ``clearance / 2``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from aiauv_gym.envs.base import attitude_error
from aiauv_gym.envs.reach_around import segment_clears
from aiauv_gym.errors import ConfigurationError


class DetourWaypointPolicy:
    """Task-mode set-points through two waypoints beside the obstacles (module docstring).

    Reads the env (end-effector pose, target, obstacles) like
    :class:`~baselines.policies.ReferencePolicy`, not the observation.

    Args:
        env: An AIAUV env in ``action_mode="task"``, possibly wrapped (the
            :class:`~aiauv_gym.wrappers.SafetyFilter` included).
        clearance: Distance kept from the safety balls at the waypoints [m].
        tolerance: Distance at which a waypoint counts as reached [m] (the default,
            the largest set-point offset of ``"task"`` mode, cuts the corners
            instead of stopping at each waypoint).
        n_directions: Candidate directions n searched for the way round.
        gain: Feedback gain of the set-point offsets, position and attitude (default
            ``1 / task_position_step``: the target itself once within one step).

    Raises:
        ConfigurationError: If the env is not in ``"task"`` mode, or for a clearance,
            tolerance or direction count out of range.
    """

    def __init__(
        self,
        env: Any,
        clearance: float = 0.06,
        tolerance: float = 0.1,
        n_directions: int = 24,
        gain: float | None = None,
    ) -> None:
        base = env.unwrapped
        if getattr(base, "action_mode", None) != "task":
            raise ConfigurationError(
                "DetourWaypointPolicy needs action_mode 'task', the env has "
                f"{getattr(base, 'action_mode', None)!r}"
            )
        if not (clearance > 0 and tolerance > 0 and n_directions >= 1):
            raise ConfigurationError(
                "clearance and tolerance must be positive and n_directions >= 1, got "
                f"{clearance}, {tolerance}, {n_directions}"
            )
        self.env = env
        self.base = base
        self.clearance = float(clearance)
        self.tolerance = float(tolerance)
        self.n_directions = int(n_directions)
        self.gain = float(1.0 / base._actions.position_step if gain is None else gain)
        self.waypoints: list[np.ndarray] = []

    def plan(self) -> list[np.ndarray]:
        """The waypoints (world frame [m]) of the env's present episode, target last."""
        base = self.base
        p0 = base.feedback_context.ee_position
        target = base.target.position
        centres = np.array([c for c, _ in base.obstacles])
        radii = np.array([r for _, r in base.obstacles]) + base.obstacle_margin
        if segment_clears(p0, target, centres, radii):
            return [target.copy()]
        u = (target - p0) / max(float(np.linalg.norm(target - p0)), 1e-12)
        centre = centres.mean(axis=0)
        helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(u, helper)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        rel = centres - centre
        best, best_extent = e1, math.inf
        for k in range(self.n_directions):
            phi = 2.0 * math.pi * k / self.n_directions
            n = math.cos(phi) * e1 + math.sin(phi) * e2
            extent = float(np.max(rel @ n + radii))
            if extent < best_extent:
                best, best_extent = n, extent
        side = (best_extent + self.clearance) * best
        along = rel @ u
        front = float(np.min(along)) - float(np.max(radii)) - self.clearance
        back = float(np.max(along)) + float(np.max(radii)) + self.clearance
        return [centre + front * u + side, centre + back * u + side, target.copy()]

    def act(self, obs: np.ndarray | None = None, start: bool = False) -> np.ndarray:
        """The task-mode action of the present state (``start``: a new episode)."""
        base = self.base
        if start or base.step_count == 0 or not self.waypoints:
            self.waypoints = self.plan()
        ctx = base.feedback_context
        p_e = ctx.ee_position
        target = self.waypoints[-1]
        centres = np.array([c for c, _ in base.obstacles])
        radii = np.array([r for _, r in base.obstacles]) + base.obstacle_margin
        while len(self.waypoints) > 1 and (
            float(np.linalg.norm(self.waypoints[0] - p_e)) < self.tolerance
            or segment_clears(p_e, target, centres, radii + 0.5 * self.clearance)
        ):
            self.waypoints.pop(0)
        r_t = ctx.base_rotation.T
        pos = r_t @ (self.waypoints[0] - p_e)
        att = r_t @ attitude_error(base.target.quaternion, ctx.ee_rotation)
        # a = -gain * (observed error): the position error is p_e - waypoint, the
        # observed attitude error is R_b^T (-attitude_error) (LinearTaskPolicy's law)
        action = np.concatenate([self.gain * pos, self.gain * att])
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """SB3's ``predict`` for one (unbatched) observation of :attr:`env`."""
        start = bool(np.any(episode_start)) if episode_start is not None else False
        return self.act(observation, start), state


# ------------------------------------------------------------------ measurement
DETOUR_ID = "aiauv_gym/AIAUVReachAround-v1"
POLICIES = ("reference", "decoupled", "waypoint", "linear", "zero", "random")
"""What :func:`measure` runs (the table of ``scripts/detour_baselines.py``):

* ``reference`` / ``decoupled``: :class:`~baselines.policies.ReferencePolicy`
  ``"hierarchical"`` / ``"decoupled"`` in ``"inputs"`` mode, no filter (as
  ``aiauv-train`` scores the reference);
* ``waypoint``: :class:`DetourWaypointPolicy`, ``"task"`` mode, task-mode QP with the
  barriers, inside :class:`~aiauv_gym.wrappers.SafetyFilter`;
* ``linear``: :class:`~baselines.policies.LinearTaskPolicy` (set-points straight at
  the target), ``zero`` (hold the end-effector) and ``random`` (uniform actions,
  seeded per episode), the same ``"task"`` mode and filter.
"""


def make_policy_env(name: str, env_kwargs: dict[str, Any] | None = None):
    """``(env, act)`` of a :data:`POLICIES` entry; ``act(obs, start, seed)``."""
    import gymnasium as gym

    from aiauv_gym.registration import register_envs
    from aiauv_gym.wrappers import SafetyFilter
    from baselines.policies import LinearTaskPolicy, ReferencePolicy

    register_envs()
    if name not in POLICIES:
        raise ConfigurationError(f"policy must be one of {POLICIES}, got {name!r}")
    kwargs = dict(env_kwargs or {})
    if name in ("reference", "decoupled"):
        env = gym.make(DETOUR_ID, **{**kwargs, "action_mode": "inputs"})
        ref = ReferencePolicy(env, "hierarchical" if name == "reference" else "decoupled")
        return env, lambda obs, start, seed: ref.act(obs, 0, start)
    env = SafetyFilter(gym.make(DETOUR_ID, **{**kwargs, "action_mode": "task"}))
    if name == "waypoint":
        way = DetourWaypointPolicy(env)
        return env, lambda obs, start, seed: way.act(obs, start)
    if name == "linear":
        lin = LinearTaskPolicy(env)
        return env, lambda obs, start, seed: lin.predict(obs)[0]
    if name == "zero":
        return env, lambda obs, start, seed: np.zeros(6, np.float32)
    state = {"rng": np.random.default_rng(0)}

    def random_act(obs, start, seed):
        if start:
            state["rng"] = np.random.default_rng(seed)
        return state["rng"].uniform(-1.0, 1.0, 6).astype(np.float32)

    return env, random_act


def measure(
    name: str, seeds: list[int], env_kwargs: dict[str, Any] | None = None
) -> dict[str, Any]:
    """One episode per seed of a :data:`POLICIES` entry; per-episode metrics.

    Returns:
        Lists by key: ``success`` (at the last step), ``final_error`` [m], ``return``,
        ``violations`` (steps with a barrier < 0), ``min_barrier`` (least over the
        episode), ``intervention_rate`` (filtered policies), ``length`` [steps];
        and ``wall_s``, the total wall time [s].
    """
    import time

    env, act = make_policy_env(name, env_kwargs)
    keys = ("success", "final_error", "return", "violations", "min_barrier")
    out: dict[str, Any] = {k: [] for k in (*keys, "intervention_rate", "length")}
    t0 = time.perf_counter()
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        ret, violations, ints, n, start = 0.0, 0, 0, 0, True
        h_min = float(info["min_barrier"])
        while True:
            obs, r, term, trunc, info = env.step(act(obs, start, seed))
            start, n, ret = False, n + 1, ret + float(r)
            violations += int(info["min_barrier"] < 0.0)
            h_min = min(h_min, float(info["min_barrier"]))
            ints += int(info.get("safety", {}).get("intervened", False))
            if term or trunc:
                break
        out["success"].append(float(info["is_success"]))
        out["final_error"].append(float(info["ee_position_error"]))
        out["return"].append(ret)
        out["violations"].append(violations)
        out["min_barrier"].append(h_min)
        out["intervention_rate"].append(ints / n)
        out["length"].append(n)
    out["wall_s"] = time.perf_counter() - t0
    env.close()
    return out


class WallFrame:
    """Where the end effector is relative to an episode's wall, along and off its line.

    Taken at the episode's start (call right after ``reset``): the unit vector u from
    the start end-effector position to the target, and the wall's plane normal to it
    through the obstacle centres' mean (they lie within millimetres of it: the target
    is at most ``target_offset`` off the wall's own line). :meth:`where` gives the end
    effector's coordinate along u measured from that plane [m] (negative: in front
    of the wall, where the CLF-CBF QP stalls; positive: past it) and its distance
    from the start-to-target line [m].
    """

    def __init__(self, env: Any) -> None:
        self.base = env.unwrapped
        self.start = self.end_effector()
        self.target = np.asarray(self.base.target.position, dtype=float).copy()
        centres = np.array([c for c, _ in self.base.obstacles], dtype=float)
        self.axis = (self.target - self.start) / np.linalg.norm(self.target - self.start)
        self.wall = float(np.mean(centres @ self.axis))

    def end_effector(self) -> np.ndarray:
        """The end effector's position now, world frame [m]."""
        base = self.base
        return base.model.end_effector_pose(base.state[: base.model.n_config])[:3, 3].copy()

    def where(self) -> tuple[float, float]:
        """(along the line from the wall [m], off the line [m]) of the end effector now."""
        p = self.end_effector()
        rel = p - self.start
        along = float(p @ self.axis) - self.wall
        return along, float(np.linalg.norm(rel - (rel @ self.axis) * self.axis))
