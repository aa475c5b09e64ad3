"""A falsifier for the safety filter: adversaries that search for a barrier violation.

Each adversary maps the (filtered) env to an action; :func:`attack` runs it for a few
seeded episodes and returns the lowest value of every barrier kind, the candidate counts
of the filter and the number of violating steps (``h < -tol``). The adversaries:

* ``uniform``, ``bang_bang``: random actions, uniform in the box or at its corners;
* ``const_plus``, ``const_minus``, ``alternating``: constant extreme actions, and
  ``(-1)^k`` flipping every step;
* ``toward_nearest``, ``toward_obstacle``, ``toward_actuation_index``,
  ``toward_joint_limits``: every input pushes along ``-sign(a)`` of the plain ECBF row
  of a barrier (the nearest barrier, or the nearest of one kind), recomputed every
  step: the barrier-gradient attack;
* ``pump``: joint torques in the direction of each joint's rate (pumping kinetic
  energy in) with the thrusters toward the obstacle;
* ``shooting``: an optimisation-based attack. Every ``replan`` steps it samples
  ``samples`` action sequences of ``horizon`` steps (bang-bang blocks of 5 steps),
  runs each on a copy of the filtered env and keeps the one with the lowest future
  barrier, then the cross-entropy method refines the sign probabilities for
  ``iterations`` rounds. It is expensive (one filtered rollout per sample).

``obstacle_near_start=True`` places the obstacle just outside the safe set at reset
(clearance ``reset_margin + 0.01`` m), so every attack starts next to a barrier.

``benchmarks/falsify_filter.py`` runs the full search; the test suite runs a subset.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from aiauv_gym.control.safe_set import MARGIN_KINDS

KINDS = MARGIN_KINDS
"""The barrier kinds (:data:`aiauv_gym.control.safe_set.MARGIN_KINDS`)."""
ADVERSARIES = (
    "uniform",
    "bang_bang",
    "const_plus",
    "const_minus",
    "alternating",
    "toward_nearest",
    "toward_obstacle",
    "toward_actuation_index",
    "toward_joint_limits",
    "pump",
    "shooting",
)

Policy = Callable[[gym.Env, np.random.Generator, int], np.ndarray]


def barrier_kind(name: str) -> str:
    """Kind of a barrier by its env name (``"obstacle1"``, ``"joint3_upper"``, ...)."""
    if name.startswith("obstacle"):
        return "obstacle"
    if name.startswith("actuation"):
        return "actuation_index"
    return "joint_limits"


def _push(env: gym.Env, kind: str | None) -> np.ndarray:
    """``-sign(a)`` of the ECBF row of the lowest barrier (of one kind, if given)."""
    base = env.unwrapped
    ctx = base.context
    best, best_h = None, np.inf
    for barrier in base.barriers:
        names = barrier.names
        if kind is not None and barrier_kind(names[0]) != kind:
            continue
        values = barrier.values(ctx)
        i = int(np.argmin(values))
        if values[i] < best_h:
            best_h, best = values[i], barrier.rows(ctx)[i]
    if best is None:
        return np.zeros(base.n_inputs)
    return -np.sign(best.a)


def _pump(env: gym.Env) -> np.ndarray:
    base = env.unwrapped
    n_c, p = base.model.n_config, base.model.n_thrusters
    action = _push(env, "obstacle")
    rates = base.state[n_c + 6 :]
    action[p:] = np.where(rates >= 0, 1.0, -1.0)
    return action


def make_policy(name: str, **shooting: Any) -> Policy:
    """The adversary ``name`` of :data:`ADVERSARIES` as ``policy(env, rng, k)``."""
    if name == "uniform":
        return lambda env, rng, k: rng.uniform(-1.0, 1.0, env.action_space.shape)
    if name == "bang_bang":
        return lambda env, rng, k: np.sign(rng.uniform(-1.0, 1.0, env.action_space.shape))
    if name == "const_plus":
        return lambda env, rng, k: np.ones(env.action_space.shape)
    if name == "const_minus":
        return lambda env, rng, k: -np.ones(env.action_space.shape)
    if name == "alternating":
        return lambda env, rng, k: np.full(env.action_space.shape, (-1.0) ** k)
    if name == "toward_nearest":
        return lambda env, rng, k: _push(env, None)
    if name.startswith("toward_"):
        kind = name[len("toward_") :]
        if kind not in KINDS:
            raise ValueError(f"unknown adversary {name!r}")
        return lambda env, rng, k: _push(env, kind)
    if name == "pump":
        return lambda env, rng, k: _pump(env)
    if name == "shooting":
        return ShootingAdversary(**shooting)
    raise ValueError(f"unknown adversary {name!r}; choose from {ADVERSARIES}")


class ShootingAdversary:
    """Random shooting + cross-entropy search for the action sequence that minimises h.

    Args:
        horizon: Steps per sequence.
        samples: Sequences per round.
        iterations: Cross-entropy rounds per plan.
        replan: Steps executed from a plan before planning again.
        block: Steps per piecewise-constant block of a sequence.
    """

    def __init__(
        self,
        horizon: int = 30,
        samples: int = 12,
        iterations: int = 2,
        replan: int = 10,
        block: int = 5,
    ) -> None:
        self.horizon, self.samples, self.iterations = horizon, samples, iterations
        self.replan, self.block = replan, block
        self._plan: np.ndarray | None = None
        self._i = 0
        self.best_found = np.inf

    def _score(self, env: gym.Env, seq: np.ndarray) -> float:
        trial = copy.deepcopy(env)
        lowest = np.inf
        for action in seq:
            *_, term, trunc, info = trial.step(action)
            lowest = min(lowest, info["min_barrier"])
            if term or trunc:
                break
        return lowest

    def _expand(self, blocks: np.ndarray) -> np.ndarray:
        return np.repeat(blocks, self.block, axis=0)[: self.horizon]

    def __call__(self, env: gym.Env, rng: np.random.Generator, k: int) -> np.ndarray:
        """The next action of the current plan (planning anew when it is used up)."""
        if self._plan is None or self._i >= self.replan or k == 0:
            m = env.action_space.shape[0]
            n_blocks = -(-self.horizon // self.block)
            prob = np.full((n_blocks, m), 0.5)
            best, best_score = None, np.inf
            for _ in range(self.iterations):
                cands = np.where(rng.uniform(size=(self.samples, n_blocks, m)) < prob, 1.0, -1.0)
                scores = np.array([self._score(env, self._expand(c)) for c in cands])
                order = np.argsort(scores)
                if scores[order[0]] < best_score:
                    best_score, best = scores[order[0]], cands[order[0]]
                elite = cands[order[: max(2, self.samples // 4)]]
                prob = 0.2 * prob + 0.8 * (elite > 0).mean(axis=0)
            self.best_found = min(self.best_found, best_score)
            self._plan, self._i = self._expand(best), 0
        action = self._plan[self._i]
        self._i += 1
        return action


def _near_start_obstacle(env: gym.Env, rng: np.random.Generator) -> list:
    base = env.unwrapped
    p_e = base.context.ee_position
    v = rng.normal(size=3)
    v /= np.linalg.norm(v)
    radius = 0.2
    dist = radius + base.obstacle_margin + base.reset_margin + 0.01
    return [(p_e + dist * v, radius)]


class _SubstepProbe:
    """Records the state the env integrates from (after its disturbance, if any)."""

    def __init__(self, inner: Callable[[np.ndarray], np.ndarray]) -> None:
        self.inner = inner
        self.x: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.x = self.inner(x)
        return self.x


def _substep_minima(base, checker, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Every barrier's minimum over the substeps of one env step from x with u."""
    plant = getattr(base, "plant", base.model)  # the simulated vehicle (and its current)
    n_sub = max(1, int(np.ceil(base.dt / plant.max_substep - 1e-9)))
    h = base.dt / n_sub
    lowest = np.full(len(base.barrier_names), np.inf)
    for _ in range(n_sub):
        x = plant.step(x, u, h)
        lowest = np.minimum(lowest, checker.barrier_values(x))
    return lowest


def attack(
    env: gym.Env,
    adversary: str,
    seeds: range | list[int],
    steps: int,
    obstacle_near_start: bool = False,
    tol: float = 1e-6,
    policy_factory: Callable[[], Policy] | None = None,
    **shooting: Any,
) -> dict[str, Any]:
    """Run one adversary on ``env`` (filtered or not) for seeded episodes.

    ``policy_factory`` (optional) makes the policy of each episode instead of
    :func:`make_policy` (``adversary`` then only names it in the result).

    Returns:
        ``{"adversary", "episodes", "steps", "min_barrier": {kind: h}, "violations",
        "candidate_counts", "uncertified"}`` (``rung_counts``: deprecated alias);
        ``violations`` counts steps with some ``h < -tol`` (the env's own barriers, at
        the control samples).
    """
    from aiauv_gym.wrappers.certificate import BackupCertifier

    base = env.unwrapped
    if not isinstance(base.__dict__.get("_disturb"), _SubstepProbe):
        base._disturb = _SubstepProbe(base._disturb)
    probe = base._disturb
    checker = BackupCertifier(base)
    kinds = np.array(base.safe_set.kinds)
    lowest = dict.fromkeys(KINDS, np.inf)
    rungs: dict[str, int] = {}
    total = violations = uncertified = 0
    for seed in seeds:
        policy = make_policy(adversary, **shooting) if policy_factory is None else policy_factory()
        rng = np.random.default_rng(10_000 + seed)
        env.reset(seed=seed)
        if obstacle_near_start:
            env.reset(seed=seed, options={"obstacles": _near_start_obstacle(env, rng)})
        checker.set_safe_set(base.safe_set)
        for k in range(steps):
            *_, term, trunc, info = env.step(policy(env, rng, k).astype(np.float32))
            total += 1
            sub = _substep_minima(base, checker, probe.x, info["applied_input"])
            for kind in KINDS:
                lowest[kind] = min(lowest[kind], float(sub[kinds == kind].min()))
            violations += int(sub.min() < -tol or info["min_barrier"] < -tol)
            safety = info.get("safety")
            if safety is not None:
                rungs[safety["source"]] = rungs.get(safety["source"], 0) + 1
                uncertified += int(not safety["certified"])
            if term or trunc:
                break
    return {
        "adversary": adversary,
        "episodes": len(seeds),
        "steps": total,
        "min_barrier": lowest,
        "violations": violations,
        "candidate_counts": rungs,
        "rung_counts": rungs,  # deprecated name of candidate_counts (0.4), removed in 0.5
        "uncertified": uncertified,
    }
