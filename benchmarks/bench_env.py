"""Steps per second of the raw env, env + safety filter, env + reference controller.

The filter is timed with random, small random (sigma 0.02) and zero actions; its
certificate (the brake rollouts) is timed separately: rollouts per step and the
time per rollout and per step, and so is its projection QP (rows and solve).

Run: ``python benchmarks/bench_env.py [--steps 2000] [--blocks 10] [--ocean]``. All are
timed in one run, one process (one core): random actions for the raw env and the
filter (worst case: the filter's QP is active most of the time), the hierarchical
CLF-ECBF controller for the reference. Episodes are reset every 200 steps so the
vehicle stays in its valid domain. The configurations are timed in interleaved blocks
(raw, filter, reference, raw, ...) and the median block is reported, so that a slow
phase of this shared machine hits all three alike. ``--ocean`` adds the raw env and
the env + filter with a constant 0.3 m/s current on the plant, and the raw env with
the ``"ocean"`` randomisation (Gauss-Markov current, perturbed plant, observation
noise), with their ratios to the same configuration in still water.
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
from baselines.policies import ReferencePolicy

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


class Runner:
    """Steps one env with one policy, block by block (policy time included)."""

    def __init__(self, env, act, seed: int = 0) -> None:
        self.env, self.act = env, act
        self.obs, _ = env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.start, self.k = True, 0
        self.rates: list[float] = []

    def block(self, steps: int) -> None:
        """Run ``steps`` steps and record their rate [steps/s]."""
        t0 = time.perf_counter()
        for _ in range(steps):
            action = self.act(self.obs, self.rng, self.start)
            self.obs, _, term, trunc, _ = self.env.step(action)
            self.start, self.k = False, self.k + 1
            if term or trunc or self.k % 200 == 0:
                self.obs, _ = self.env.reset()
                self.start = True
        self.rates.append(steps / (time.perf_counter() - t0))


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    p.add_argument("--steps", type=positive_int, default=2000, help="steps per configuration")
    p.add_argument("--blocks", type=positive_int, default=10, help="interleaved blocks")
    p.add_argument("--ocean", action="store_true", help="add current/mismatch/noise configs")
    args = p.parse_args()

    def random_action(obs, rng, start):
        return rng.uniform(-1, 1, 15).astype(np.float32)

    def small_action(obs, rng, start):
        return np.clip(rng.normal(0.0, 0.02, 15), -1, 1).astype(np.float32)

    def zero_action(obs, rng, start):
        return np.zeros(15, np.float32)

    raw = gym.make(ENV, action_mode="inputs").unwrapped
    filtered = SafetyFilter(gym.make(ENV, action_mode="inputs").unwrapped)
    small = SafetyFilter(gym.make(ENV, action_mode="inputs").unwrapped)
    zero = SafetyFilter(gym.make(ENV, action_mode="inputs").unwrapped)
    cert_time = {"random": [0.0, 0], "small": [0.0, 0], "zero": [0.0, 0]}
    proj_time = {"random": [0.0, 0], "small": [0.0, 0], "zero": [0.0, 0]}
    for key, f in (("random", filtered), ("small", small), ("zero", zero)):
        inner = f.certifier.certify

        def timed(x, u, margins=None, inner=inner, acc=cert_time[key]):
            t0 = time.perf_counter()
            out = inner(x, u, margins)
            acc[0] += time.perf_counter() - t0
            acc[1] += 1
            return out

        f.certifier.certify = timed
        project = f._project

        def timed_projection(u_rl, u_prev, inner=project, acc=proj_time[key]):
            t0 = time.perf_counter()
            out = inner(u_rl, u_prev)
            acc[0] += time.perf_counter() - t0
            acc[1] += 1
            return out

        f._project = timed_projection
    ref_env = gym.make(ENV, action_mode="inputs").unwrapped
    task_env = gym.make(ENV, action_mode="task").unwrapped
    ref = ReferencePolicy(ref_env)

    def ref_action(obs, rng, start):
        return ref.predict(obs, episode_start=np.array([start]))[0]

    runners = {
        "raw env (random actions)": Runner(raw, random_action),
        "env + SafetyFilter (random actions)": Runner(filtered, random_action),
        "env + SafetyFilter (small random actions)": Runner(small, small_action),
        "env + SafetyFilter (zero actions)": Runner(zero, zero_action),
        "env + reference controller (hierarchical)": Runner(ref_env, ref_action),
        "task-mode env, QP with barriers (random set-points)": Runner(
            task_env, lambda obs, rng, start: rng.uniform(-1, 1, 6).astype(np.float32)
        ),
    }
    still = {}
    if args.ocean:
        current = {"current": (0.3, 0.0, 0.0)}
        ocean = {
            "raw env, current 0.3 m/s": (gym.make(ENV, **current).unwrapped, False),
            "env + SafetyFilter, current 0.3 m/s": (gym.make(ENV, **current).unwrapped, True),
            "raw env, 'ocean' randomisation": (
                gym.make(ENV, randomization="ocean").unwrapped,
                False,
            ),
        }
        for name, (env, with_filter) in ocean.items():
            runners[name] = Runner(SafetyFilter(env) if with_filter else env, random_action)
            still[name] = (
                "env + SafetyFilter (random actions)" if with_filter else "raw env (random actions)"
            )
    for r in runners.values():
        r.block(50)  # warm-up (numba, solvers)
        r.rates.clear()
    for acc in (*cert_time.values(), *proj_time.values()):
        acc[:] = [0.0, 0]
    per_block = max(args.steps // args.blocks, 1)
    for _ in range(args.blocks):
        for r in runners.values():
            r.block(per_block)
    results = {name: float(np.median(r.rates)) for name, r in runners.items()}
    targets = {"raw env (random actions)": 2000, "env + SafetyFilter (random actions)": 1000}
    print(
        f"machine: {platform.processor() or platform.machine()}, python "
        f"{platform.python_version()}, {args.steps} steps each, median of {args.blocks} "
        "interleaved blocks\n"
    )
    print("| configuration | steps/s | target | ratio to raw |")
    print("|---|---|---|---|")
    base = results["raw env (random actions)"]
    for name, rate in results.items():
        if name not in still:
            print(f"| {name} | {rate:.0f} | {targets.get(name, '-')} | {rate / base:.2f} |")
    print(
        "\n| filter actions | rollouts per step | ms per rollout | certificate ms per step "
        "| projections per step | projection (QP + rows) ms per step |"
    )
    print("|---|---|---|---|---|---|")
    steps = args.blocks * per_block
    for key, (total, count) in cert_time.items():
        p_total, p_count = proj_time[key]
        print(
            f"| {key} | {count / steps:.2f} | {1e3 * total / max(count, 1):.3f} | "
            f"{1e3 * total / steps:.3f} | {p_count / steps:.2f} | {1e3 * p_total / steps:.3f} |"
        )
    if still:
        print("\n| configuration | steps/s | still-water configuration | ratio |")
        print("|---|---|---|---|")
        for name, ref_name in still.items():
            ratio = results[name] / results[ref_name]
            print(f"| {name} | {results[name]:.0f} | {ref_name} | {ratio:.3f} |")


if __name__ == "__main__":
    main()
