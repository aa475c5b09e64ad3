"""Steps per second of env + SafetyFilter(robust=True), its estimator's cost apart.

Random inputs (the filter's worst case), Reach, still water and a 0.3 m/s current;
today's filter (``robust=False``), the robust filter and the robust filter on its
NumPy reference path (``compiled = False`` for the estimator and the tube: the code
before the kernels) and the velocity-only backup of earlier versions
(``RobustSpec(hold_configuration=False)``) timed in the same interleaved blocks, the
median block reported.
Inside the robust filter, the time of the disturbance observer
(:meth:`DisturbanceObserver.update`) and of the tube's state terms (the
current-sensitivity predictions, computed at the viability check) are summed apart.
Then the estimator alone: ``DisturbanceObserver.update`` on recorded periods,
compiled and NumPy, with and without the certificate's prediction handed over.

    python benchmarks/bench_robust.py --steps 1000 --blocks 5
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.control.disturbance import DisturbanceObserver
from aiauv_gym.model import AIAUV
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import RobustSpec, SafetyFilter
from aiauv_gym.wrappers.robust import DEFAULT_OBSERVER

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


class Runner:
    """Steps one filtered env with random actions, resetting every 200 steps."""

    def __init__(self, env: SafetyFilter, compiled: bool = True) -> None:
        self.env, self.rng, self.k, self.rates = env, np.random.default_rng(0), 0, []
        self.seed = 0
        self.est = self.terms = 0.0
        robust = env._robust
        if robust is not None:
            robust.compiled = robust.observer.compiled = compiled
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
        self.env.reset(seed=self.seed)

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
        for name, robust in (
            ("robust=False", False),
            ("robust=True", True),
            ("robust=True, NumPy reference", True),
            ("robust=True, velocity-only backup", RobustSpec(hold_configuration=False)),
        ):
            env = SafetyFilter(gym.make(ENV, action_mode="inputs", **kw), robust=robust)
            configs[(water, name)] = Runner(env, compiled="NumPy" not in name)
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
    for (water, name), r in configs.items():
        robust = name != "robust=False"
        est = f"{1e3 * r.est / steps:.2f}" if robust else "-"
        terms = f"{1e3 * r.terms / steps:.2f}" if robust else "-"
        print(f"| {water} | {name} | {np.median(r.rates):.0f} | {est} | {terms} |")
    for water in ("still water", "current 0.3 m/s"):
        base = np.median(configs[(water, "robust=False")].rates)
        fast = np.median(configs[(water, "robust=True")].rates)
        ref = np.median(configs[(water, "robust=True, NumPy reference")].rates)
        flat = np.median(configs[(water, "robust=True, velocity-only backup")].rates)
        print(
            f"\n{water}: robust=True / robust=False {fast / base:.2f}, "
            f"robust=True / NumPy reference {fast / ref:.2f}, "
            f"robust=True / velocity-only backup {fast / flat:.2f}"
        )
    estimator_alone(args.blocks)


def estimator_alone(blocks: int, periods: int = 100) -> None:
    """Microseconds per ``DisturbanceObserver.update`` on recorded periods (median block)."""
    env = gym.make(ENV, action_mode="inputs", current=(0.3, 0.0, 0.0)).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rec = []
    dt = env.plant_spec.dt
    own = AIAUV(
        env.model.params, integrator=env.model.integrator, max_substep=env.model.max_substep
    )
    for _ in range(periods):
        x = env.state.copy()
        env.step(rng.uniform(-0.3, 0.3, 15).astype(np.float32))
        rec.append((x, env.last_input.copy(), env.state.copy()))
    cases = {}
    for compiled in (True, False):
        for given in (False, True):
            obs = DisturbanceObserver(env.model, dt, **DEFAULT_OBSERVER, compiled=compiled)
            preds = []
            for x, u, _ in rec:  # the model's own prediction at zero current, per period
                preds.append(own.step(x, u, dt) if given else None)
            cases[(compiled, given)] = (obs, preds, [])
    for _ in range(blocks):
        for obs, preds, times in cases.values():
            obs.reset()  # the handed-over prediction is at zero current: the first update's
            t0 = time.perf_counter()
            for (x, u, xn), p in zip(rec, preds, strict=True):
                obs.update(x, u, xn, p)
                obs.reset()
            times.append((time.perf_counter() - t0) / periods)
    print("\n| estimator alone (each update from the prior) | us per update (median block) |")
    print("|---|---|")
    for (compiled, given), (_, _, times) in cases.items():
        name = ("compiled" if compiled else "NumPy reference") + (
            ", prediction handed over" if given else ""
        )
        print(f"| {name} | {1e6 * np.median(times):.0f} |")


if __name__ == "__main__":
    main()
