"""Seconds from import to the first filtered steps: the numba compile (or cache load).

Run it twice after deleting the caches (``find aiauv_gym -name '*.nb[ic]' -delete``):
the first run compiles every kernel the env and the SafetyFilter use, the second loads
them from the cache. Run: ``python benchmarks/compile_time.py``.
"""

from __future__ import annotations

import time

START = time.perf_counter()

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from aiauv_gym.registration import register_envs  # noqa: E402
from aiauv_gym.wrappers import SafetyFilter  # noqa: E402


def main() -> None:
    """Build, reset and step the filtered env; print the seconds since import."""
    register_envs()
    env = SafetyFilter(gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs"))
    env.reset(seed=0)
    for k in range(5):
        env.step(np.full(15, (-1.0) ** k, np.float32))
    print(f"import to 5 filtered steps: {time.perf_counter() - START:.1f} s")


if __name__ == "__main__":
    main()
