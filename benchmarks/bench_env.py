"""Steps per second of the raw env, env + safety filter, env + reference controller.

Run: ``python benchmarks/bench_env.py [--steps 2000]``. All three are timed in one run,
same machine state, one process (one core): random actions for the raw env and the
filter (worst case: the filter's QP is active most of the time), the hierarchical
CLF-ECBF controller for the reference. Episodes are reset every 200 steps so the
vehicle stays in its valid domain.
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from baselines.policies import ReferencePolicy

register_envs()
ENV = "aiauv_gym/AIAUVReach-v0"


def timed(env, act, steps: int, seed: int = 0) -> float:
    """Median steps/s over 5 blocks of ``steps // 5`` steps (policy time included)."""
    rates = []
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    start, k = True, 0
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(steps // 5):
            action = act(obs, rng, start)
            obs, _, term, trunc, _ = env.step(action)
            start, k = False, k + 1
            if term or trunc or k % 200 == 0:
                obs, _ = env.reset()
                start = True
        rates.append((steps // 5) / (time.perf_counter() - t0))
    return float(np.median(rates))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=2000)
    args = p.parse_args()

    def random_action(obs, rng, start):
        return rng.uniform(-1, 1, 15).astype(np.float32)

    raw = gym.make(ENV).unwrapped
    filtered = SafetyFilter(gym.make(ENV).unwrapped)
    ref_env = gym.make(ENV).unwrapped
    ref = ReferencePolicy(ref_env)

    def ref_action(obs, rng, start):
        return ref.predict(obs, episode_start=np.array([start]))[0]

    for env, act in ((raw, random_action), (filtered, random_action), (ref_env, ref_action)):
        timed(env, act, 50)  # warm-up (numba, solvers)
    results = {
        "raw env (random actions)": timed(raw, random_action, args.steps),
        "env + SafetyFilter (random actions)": timed(filtered, random_action, args.steps),
        "env + reference controller (hierarchical)": timed(ref_env, ref_action, args.steps),
    }
    targets = {"raw env (random actions)": 2000, "env + SafetyFilter (random actions)": 1000}
    print(
        f"machine: {platform.processor() or platform.machine()}, python "
        f"{platform.python_version()}, {args.steps} steps each, median of 5 blocks\n"
    )
    print("| configuration | steps/s | target | ratio to raw |")
    print("|---|---|---|---|")
    base = results["raw env (random actions)"]
    for name, rate in results.items():
        print(f"| {name} | {rate:.0f} | {targets.get(name, '-')} | {rate / base:.2f} |")


if __name__ == "__main__":
    main()
