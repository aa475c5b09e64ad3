"""Measure the action modes with fixed policies, to choose the default ``action_mode``.

    python scripts/compare_action_modes.py --episodes 5

For each mode (``inputs``, ``input_rates``, ``task``), with and without the safety
(the ``SafetyFilter`` wrapper for the input modes; the QP's own barriers for
``task``), runs the zero policy, uniform random actions and, in task mode, the fixed
linear policy ``a = -10 (ee_position_error, ee_attitude_error)`` (observation in the
base frame) on the same seeded Reach episodes, and prints a markdown table: mean
return, success rate at the last step, violating steps per episode, share of steps
with a clipped input, mean final end-effector error, wall time per step.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from baselines.policies import LinearTaskPolicy

register_envs()
ENV = "aiauv_gym/AIAUVReach-v1"


def make(mode: str, safe: bool, steps: int) -> gym.Env:
    """The Reach env in ``mode``; ``safe``: filter (input modes) or QP barriers (task)."""
    kwargs = {"action_mode": mode, "max_episode_steps": steps}
    if mode == "task":
        return gym.make(ENV, task_barriers=safe, **kwargs)
    env = gym.make(ENV, **kwargs)
    return SafetyFilter(env) if safe else env


def run(env: gym.Env, act, seeds: list[int]) -> dict[str, float]:
    """Mean metrics of ``act`` over one episode per seed."""
    rets, succ, cost, clipped, err, n, wall = [], [], [], 0, [], 0, 0.0
    rng = np.random.default_rng(0)
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        ret = c = 0.0
        while True:
            t0 = time.perf_counter()
            obs, r, term, trunc, info = env.step(act(obs, rng))
            wall += time.perf_counter() - t0
            ret, c, n = ret + r, c + info["cost"], n + 1
            clipped += int(info["input_clipped"])
            if term or trunc:
                break
        rets.append(ret)
        succ.append(info["is_success"])
        cost.append(c)
        err.append(info["ee_position_error"])
    return {
        "return": float(np.mean(rets)),
        "success": float(np.mean(succ)),
        "cost": float(np.mean(cost)),
        "clipped": clipped / n,
        "final_error": float(np.mean(err)),
        "step_ms": 1e3 * wall / n,
        "length": n / len(seeds),
    }


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--seed", type=int, default=1000)
    args = p.parse_args()
    seeds = list(range(args.seed, args.seed + args.episodes))
    print(
        "| mode | safety | policy | return | success | cost/episode | clipped steps "
        "| final EE error [m] | length | step [ms] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mode in ("inputs", "input_rates", "task"):
        for safe in (False, True):
            env = make(mode, safe, args.steps)
            dim = env.action_space.shape[0]
            pols = {
                "zero": lambda obs, rng, d=dim: np.zeros(d, np.float32),
                "random": lambda obs, rng, d=dim: rng.uniform(-1, 1, d).astype(np.float32),
            }
            if mode == "task":
                linear = LinearTaskPolicy(env)
                pols["linear -10 err"] = lambda obs, rng, p=linear: p.predict(obs)[0]
            for name, act in pols.items():
                m = run(env, act, seeds)
                print(
                    f"| {mode} | {'yes' if safe else 'no'} | {name} | {m['return']:.1f} | "
                    f"{m['success']:.2f} | {m['cost']:.1f} | {m['clipped']:.2f} | "
                    f"{m['final_error']:.3f} | {m['length']:.0f} | {m['step_ms']:.2f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
