"""Speed of the AIAUV model: dynamics, one RK4 step, the mass matrix and ``terms``.

Run ``python benchmarks/bench_model.py``. Prints medians in microseconds (per call,
from ``time.perf_counter`` loops of many calls after a warm-up) as a markdown table,
for the default vehicle and uniform chains of 4, 8 and 16 joints, the growth
exponent between 8 and 16 joints, and what numba earns over the pure-Python path
(the same calls in a subprocess with ``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from aiauv_gym.model import AIAUV, VehicleParams

DT = 0.01  # one RK4 step: dt equals max_substep, so exactly one substep
TARGETS_US = {"dynamics": 50.0, "rk4_step": 250.0}
CHAIN_JOINTS = (4, 8, 16)


def median_us(fn: Callable[[], object], repeats: int = 7, budget_s: float = 0.03) -> float:
    """Median over ``repeats`` loops of the per-call time of ``fn`` [us]."""
    for _ in range(3):  # warm-up (numba compile/cache load, caches)
        fn()
    start = time.perf_counter()
    fn()
    once = max(time.perf_counter() - start, 1e-7)
    calls = max(1, min(20000, int(budget_s / once)))
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - start) / calls)
    return 1e6 * float(np.median(samples))


def setup(params: VehicleParams) -> tuple[AIAUV, np.ndarray, np.ndarray]:
    """A model with max_substep = DT and a seeded random state and input."""
    model = AIAUV(params, max_substep=DT)
    rng = np.random.default_rng(0)
    n = model.n_joints
    x = model.initial_state(
        p=(1.43, 2.2, -10.0),
        theta=rng.uniform(-0.8, 0.8, n),
        zeta=rng.uniform(-0.3, 0.3, 6 + n),
    )
    u = rng.uniform(-20.0, 20.0, model.n_inputs)
    return model, x, u


def measure(params: VehicleParams, functions: tuple[str, ...]) -> dict[str, float]:
    """Median per-call times [us] of the named model calls."""
    model, x, u = setup(params)
    theta = x[7 : model.n_config]
    calls = {
        "dynamics": lambda: model.dynamics(x, u),
        "rk4_step": lambda: model.step(x, u, DT),
        "mass_matrix": lambda: model.mass_matrix(theta),
        "terms": lambda: model.terms(x),
    }
    return {name: median_us(calls[name]) for name in functions}


def pure_python_times() -> dict[str, float]:
    """The default vehicle's dynamics and RK4 step with numba disabled, in a subprocess."""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run(
        [sys.executable, __file__, "--pure"], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    """Print the markdown table."""
    names = ("dynamics", "rk4_step", "mass_matrix", "terms")
    rows = {"eelume (default)": (8, measure(VehicleParams.eelume(), names))}
    for n in CHAIN_JOINTS:
        rows[f"chain({n})"] = (n, measure(VehicleParams.chain(n), names))
    pure = pure_python_times()

    print("| vehicle | joints | dynamics [us] | RK4 step [us] | mass_matrix [us] | terms [us] |")
    print("|---|---|---|---|---|---|")
    for label, (n, t) in rows.items():
        print(f"| {label} | {n} | " + " | ".join(f"{t[k]:.1f}" for k in names) + " |")
    t8, t16 = rows["chain(8)"][1], rows["chain(16)"][1]
    growth = [math.log(t16[k] / t8[k]) / math.log(2.0) for k in names]
    print("| growth exponent 8 -> 16 | | " + " | ".join(f"{g:.2f}" for g in growth) + " |")
    print(f"| target | | <= {TARGETS_US['dynamics']:.0f} | <= {TARGETS_US['rk4_step']:.0f} | | |")
    default = rows["eelume (default)"][1]
    print(
        f"| pure Python (NUMBA_DISABLE_JIT=1), eelume | 8 | {pure['dynamics']:.0f} | "
        f"{pure['rk4_step']:.0f} | | |"
    )
    print(
        f"| numba speed-up, eelume | | {pure['dynamics'] / default['dynamics']:.0f}x | "
        f"{pure['rk4_step'] / default['rk4_step']:.0f}x | | |"
    )
    print()
    for key, label in (("dynamics", "dynamics"), ("rk4_step", "RK4 step")):
        ok = default[key] <= TARGETS_US[key]
        verdict = "meets" if ok else "MISSES"
        print(
            f"default vehicle {label}: {default[key]:.1f} us, {verdict} the target "
            f"<= {TARGETS_US[key]:.0f} us"
        )


if __name__ == "__main__":
    if "--pure" in sys.argv:
        model, x, u = setup(VehicleParams.eelume())
        times = {
            "dynamics": median_us(lambda: model.dynamics(x, u), repeats=5, budget_s=0.2),
            "rk4_step": median_us(lambda: model.step(x, u, DT), repeats=5, budget_s=0.2),
        }
        print(json.dumps(times))
    else:
        main()
