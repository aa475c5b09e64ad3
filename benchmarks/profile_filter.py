"""Where the time of an env + SafetyFilter step goes, part by part.

Wraps the filter's certificate, projection, brake and barrier calls and the env's
step with timers, runs Reach in inputs mode with random (or small random) actions and
prints milliseconds per step of each part, the rung counts and the rollouts' lengths.
The wrappers add a few microseconds per call; use ``bench_env.py`` for the rate.

Run: ``python benchmarks/profile_filter.py [--steps 2000] [--actions random|small]``.
"""

from __future__ import annotations

import argparse
import collections
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--steps", type=positive_int, default=2000, help="filtered steps")
    p.add_argument(
        "--actions", choices=("random", "small"), default="random", help="the agent's actions"
    )
    args = p.parse_args()
    env = SafetyFilter(gym.make(ENV, action_mode="inputs").unwrapped)
    total: dict[str, float] = collections.defaultdict(float)
    calls: dict[str, int] = collections.defaultdict(int)
    periods: dict[str, list[int]] = collections.defaultdict(list)

    def timed(obj, name: str, key: str) -> None:
        inner = getattr(obj, name)

        def run(*a, **k):
            t0 = time.perf_counter()
            out = inner(*a, **k)
            total[key] += time.perf_counter() - t0
            calls[key] += 1
            if key == "certify":
                periods[out.reason].append(out.steps)
            return out

        setattr(obj, name, run)

    cert, base = env.certifier, env.unwrapped
    timed(cert, "certify", "certify")
    timed(cert, "brake", "brake")
    timed(cert, "barrier_values", "barrier_values")
    timed(env, "_project", "projection (rows + QP)")
    timed(env, "filter_input", "filter_input (all of the filter)")
    timed(base, "step", "env step")
    rng = np.random.default_rng(0)

    def action() -> np.ndarray:
        if args.actions == "random":
            return rng.uniform(-1, 1, 15).astype(np.float32)
        return np.clip(rng.normal(0.0, 0.02, 15), -1, 1).astype(np.float32)

    env.reset(seed=0)
    for _ in range(50):  # warm-up (numba, solvers)
        env.step(action())
    for d in (total, calls, periods):
        d.clear()
    rungs: collections.Counter = collections.Counter()
    env.reset(seed=1)
    t0 = time.perf_counter()
    for k in range(args.steps):
        *_, term, trunc, info = env.step(action())
        rungs[info["safety"]["source"]] += 1
        if term or trunc or (k + 1) % 200 == 0:
            env.reset()
    wall = time.perf_counter() - t0
    n = args.steps
    print(f"{n / wall:.0f} steps/s, {1e3 * wall / n:.3f} ms per step ({args.actions} actions)\n")
    print("| part | ms per step | calls per step | us per call |")
    print("|---|---|---|---|")
    for key in sorted(total, key=lambda k: -total[k]):
        us = 1e6 * total[key] / max(calls[key], 1)
        print(f"| {key} | {1e3 * total[key] / n:.3f} | {calls[key] / n:.2f} | {us:.1f} |")
    print(f"\nrungs: {dict(rungs)}")
    for reason, steps in periods.items():
        print(f"{reason} rollouts: {len(steps)}, mean {np.mean(steps):.2f} periods")


if __name__ == "__main__":
    main()
