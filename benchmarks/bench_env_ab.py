"""Side-by-side env speed of this checkout and an older commit, in one process.

Run: ``python benchmarks/bench_env_ab.py --base-ref aff9288 [--steps 3000] [--blocks 15]
[--task-rates]``
from a git checkout. The script exports ``--base-ref`` with ``git archive`` into a
temporary folder (kept per commit, so its numba cache is reused), renames its package
to ``aiauv_gym_base`` (imports rewritten) and imports both versions into this process.
The raw env and the env + SafetyFilter of both versions (and, unless ``--current 0``,
this checkout's env with a constant current of that speed along x) then run in
interleaved blocks of seeded random actions, episodes reset every 200 steps; the
median block rate and the median of the per-round ratios (blocks adjacent in time)
are printed. Separate processes are no good on a shared machine: whole processes
land in slow or fast phases (10-30 % apart) and drown a few-per-cent difference.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _ab import import_base  # noqa: E402

from aiauv_gym.cli_types import DefaultsHelpFormatter, nonnegative_float, positive_int


class Runner:
    """Steps one env with seeded random actions, block by block."""

    def __init__(self, env, seed: int = 0) -> None:
        self.env = env
        env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self.rates: list[float] = []

    def block(self, steps: int) -> None:
        """Run ``steps`` steps and record their rate [steps/s]."""
        shape = (steps, *self.env.action_space.shape)
        actions = self.rng.uniform(-1, 1, shape).astype(np.float32)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = self.env.step(a)
            self.k += 1
            if term or trunc or self.k % 200 == 0:
                self.env.reset()
        self.rates.append(steps / (time.perf_counter() - t0))


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--base-ref", default="main", help="git commit or branch to compare with")
    p.add_argument("--steps", type=positive_int, default=3000, help="steps per configuration")
    p.add_argument("--blocks", type=positive_int, default=15, help="interleaved rounds")
    p.add_argument(
        "--current", type=nonnegative_float, default=0.3, help="current speed [m/s]; 0: none"
    )
    p.add_argument(
        "--task-rates",
        action="store_true",
        help="also the env + SafetyFilter in action mode task_rates (train.py's default)",
    )
    args = p.parse_args()
    commit = import_base(args.base_ref)
    base_reach = importlib.import_module("aiauv_gym_base.envs.reach")
    base_filter = importlib.import_module("aiauv_gym_base.wrappers")
    new_reach = importlib.import_module("aiauv_gym.envs.reach")
    new_filter = importlib.import_module("aiauv_gym.wrappers")
    runners = {
        "raw env [base]": Runner(base_reach.AIAUVReachEnv()),
        "raw env [new]": Runner(new_reach.AIAUVReachEnv()),
        "env + SafetyFilter [base]": Runner(base_filter.SafetyFilter(base_reach.AIAUVReachEnv())),
        "env + SafetyFilter [new]": Runner(new_filter.SafetyFilter(new_reach.AIAUVReachEnv())),
    }
    pairs = [
        ("raw env [new]", "raw env [base]"),
        ("env + SafetyFilter [new]", "env + SafetyFilter [base]"),
    ]
    if args.task_rates:
        task = {"action_mode": "task_rates"}
        runners["task_rates + SafetyFilter [base]"] = Runner(
            base_filter.SafetyFilter(base_reach.AIAUVReachEnv(**task))
        )
        runners["task_rates + SafetyFilter [new]"] = Runner(
            new_filter.SafetyFilter(new_reach.AIAUVReachEnv(**task))
        )
        pairs.append(("task_rates + SafetyFilter [new]", "task_rates + SafetyFilter [base]"))
    if args.current > 0:
        current = (args.current, 0.0, 0.0)
        runners["raw env, current [new]"] = Runner(new_reach.AIAUVReachEnv(current=current))
        runners["env + SafetyFilter, current [new]"] = Runner(
            new_filter.SafetyFilter(new_reach.AIAUVReachEnv(current=current))
        )
        pairs += [
            ("raw env, current [new]", "raw env [new]"),
            ("env + SafetyFilter, current [new]", "env + SafetyFilter [new]"),
        ]
    for r in runners.values():
        r.block(100)  # warm-up: numba compilation or cache load, solvers
        r.rates.clear()
    per_block = max(args.steps // args.blocks, 1)
    for _ in range(args.blocks):
        for r in runners.values():
            r.block(per_block)
    print(
        f"base: {args.base_ref} ({commit[:7]}), {args.steps} steps per configuration in "
        f"{args.blocks} interleaved rounds, random actions; median block [steps/s]\n"
    )
    print("| configuration | steps/s |")
    print("|---|---|")
    for name, r in runners.items():
        print(f"| {name} | {np.median(r.rates):.0f} |")
    print("\n| ratio | median of per-round ratios | range |")
    print("|---|---|---|")
    for a, b in pairs:
        ratios = np.array(runners[a].rates) / np.array(runners[b].rates)
        print(f"| {a} / {b} | {np.median(ratios):.3f} | {ratios.min():.2f}-{ratios.max():.2f} |")


if __name__ == "__main__":
    main()
