"""Steps per second of the detour env with ``shaping="path"`` against ``"euclidean"``.

The path shaping evaluates :func:`~aiauv_gym.envs.reach_around.detour_distance` twice
per step (the ``position`` and the ``progress`` term). Both envs step the same random
inputs (``inputs`` mode, +-0.1 of full scale, reset at episode end) in interleaved
blocks; the median block of each and their ratio are printed.

    python benchmarks/bench_detour_shaping.py --steps 2000 --blocks 10
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.registration import register_envs

ID = "aiauv_gym/AIAUVReachAround-v1"


def main() -> None:
    """Print the medians and the ratio."""
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--steps", type=positive_int, default=2000, help="steps per configuration")
    p.add_argument("--blocks", type=positive_int, default=10, help="interleaved blocks")
    args = p.parse_args()
    register_envs()
    envs = {s: gym.make(ID, action_mode="inputs", shaping=s) for s in ("euclidean", "path")}
    rngs = {s: np.random.default_rng(0) for s in envs}
    rates: dict[str, list[float]] = {s: [] for s in envs}
    for env in envs.values():
        env.reset(seed=0)
    per = max(args.steps // args.blocks, 1)
    for block in range(args.blocks + 1):  # the first block warms up
        for s, env in envs.items():
            t0 = time.perf_counter()
            for _ in range(per):
                action = rngs[s].uniform(-0.1, 0.1, 15).astype(np.float32)
                *_, term, trunc, _ = env.step(action)
                if term or trunc:
                    env.reset()
            if block:
                rates[s].append(per / (time.perf_counter() - t0))
    med = {s: float(np.median(r)) for s, r in rates.items()}
    for s, m in med.items():
        print(f"shaping={s!r}: {m:.0f} steps/s (median of {args.blocks} blocks of {per})")
    print(f"path / euclidean: {med['path'] / med['euclidean']:.3f}")


if __name__ == "__main__":
    main()
