"""Steps per second of env + SafetyFilter(robust=True), its estimator's cost apart.

Random inputs (the filter's worst case), Reach, still water and a 0.3 m/s current;
today's filter (``robust=False``) timed in the same interleaved blocks, the median
block reported. Inside the robust filter, the time of the disturbance observer
(:meth:`DisturbanceObserver.update` and the viability check) and of the tube's
state terms (the current-sensitivity predictions) are summed apart.

    python benchmarks/bench_robust.py --steps 1000 --blocks 5
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


class Runner:
    """Steps one filtered env with random actions, resetting every 200 steps."""

    def __init__(self, env: SafetyFilter) -> None:
        self.env, self.rng, self.k, self.rates = env, np.random.default_rng(0), 0, []
        self.seed = 0
        self.env.reset(seed=self.seed)
        self.est = self.terms = 0.0
        robust = env._robust
        if robust is not None:
            inner_terms, inner_obs = robust._state_terms, robust.observe

            def terms(x, inner=inner_terms):
                t0 = time.perf_counter()
                out = inner(x)
                self.terms += time.perf_counter() - t0
                return out

            def observe(*a, inner=inner_obs):
                t0 = time.perf_counter()
                inner(*a)
                self.est += time.perf_counter() - t0

            robust._state_terms, robust.observe = terms, observe

    def block(self, n: int) -> None:
        t0 = time.perf_counter()
        for _ in range(n):
            *_, term, trunc, _ = self.env.step(self.rng.uniform(-1, 1, 15).astype(np.float32))
            self.k += 1
            if term or trunc or self.k % 200 == 0:
                self.seed += 1
                self.env.reset(seed=self.seed)
        self.rates.append(n / (time.perf_counter() - t0))


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--steps", type=positive_int, default=1000, help="steps per block")
    p.add_argument("--blocks", type=positive_int, default=5, help="interleaved blocks")
    args = p.parse_args()
    configs = {}
    for water, kw in (("still water", {}), ("current 0.3 m/s", {"current": (0.3, 0.0, 0.0)})):
        for robust in (False, True):
            env = SafetyFilter(gym.make(ENV, action_mode="inputs", **kw), robust=robust)
            configs[(water, robust)] = Runner(env)
    for r in configs.values():
        r.block(20)  # warm-up
        r.rates.clear()
        r.est = r.terms = 0.0
    per = max(args.steps // args.blocks, 1)
    for _ in range(args.blocks):
        for r in configs.values():
            r.block(per)
    steps = per * args.blocks
    print(f"machine: {platform.processor() or platform.machine()}, {steps} steps each\n")
    print("| water | filter | steps/s (median block) | estimator ms/step | tube terms ms/step |")
    print("|---|---|---|---|---|")
    for (water, robust), r in configs.items():
        est = f"{1e3 * r.est / steps:.2f}" if robust else "-"
        terms = f"{1e3 * r.terms / steps:.2f}" if robust else "-"
        name = "robust=True" if robust else "robust=False"
        print(f"| {water} | {name} | {np.median(r.rates):.0f} | {est} | {terms} |")


if __name__ == "__main__":
    main()
