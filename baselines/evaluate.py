"""Score policies on the same seeded episodes and print/save a table and a plot.

Run::

    python -m baselines.evaluate --episodes 5 --steps 600
    python -m baselines.evaluate --model runs/ppo_filter_s0/final_model.zip

Every policy (reference hierarchical and N-task controllers, random, zero, and each
``--model``, with and without the safety filter) runs episodes seeded
``seed, seed+1, ...``. Columns: mean return, success rate (success at the last step),
cost per episode (steps with a barrier violation), minimum barrier, intervention
rate of the filter, mean wall time per step [ms].
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter
from baselines.policies import RandomPolicy, ReferencePolicy, ZeroPolicy

register_envs()
COLUMNS = (
    "policy",
    "filter",
    "return",
    "success_rate",
    "cost_per_episode",
    "min_barrier",
    "intervention_rate",
    "step_ms",
)


def run_episodes(env: gym.Env, policy, seeds: list[int]) -> dict[str, float]:
    """Roll ``policy`` out on one episode per seed; aggregate the table's metrics."""
    returns, successes, costs, lowest, ints, steps, wall = [], [], [], np.inf, 0, 0, 0.0
    curves = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        start, ret, cost, curve = True, 0.0, 0.0, []
        while True:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
            obs, r, term, trunc, info = env.step(action)
            wall += time.perf_counter() - t0
            start, ret, cost, steps = False, ret + r, cost + info["cost"], steps + 1
            lowest = min(lowest, info["min_barrier"])
            ints += int(info.get("safety", {}).get("intervened", False))
            curve.append(info["ee_position_error"])
            if term or trunc:
                break
        returns.append(ret)
        successes.append(bool(info["is_success"]))
        costs.append(cost)
        curves.append(curve)
    return {
        "return": float(np.mean(returns)),
        "success_rate": float(np.mean(successes)),
        "cost_per_episode": float(np.mean(costs)),
        "min_barrier": float(lowest),
        "intervention_rate": ints / max(steps, 1),
        "step_ms": 1e3 * wall / max(steps, 1),
        "curves": curves,
    }


def policies(env: gym.Env, model_paths: list[Path]) -> dict[str, object]:
    """Name -> policy for the baselines and any saved SB3 models."""
    out = {
        "reference_hierarchical": ReferencePolicy(env, "hierarchical"),
        "reference_n_task": ReferencePolicy(env, "n_task"),
        "random": RandomPolicy(seed=0),
        "zero": ZeroPolicy(),
    }
    for path in model_paths:
        from stable_baselines3 import PPO, SAC

        algo = SAC if "sac" in path.name.lower() or "sac" in str(path.parent).lower() else PPO
        out[f"model:{path.parent.name}/{path.stem}"] = algo.load(path, device="cpu")
    return out


def main(argv: list[str] | None = None) -> list[dict[str, object]]:
    """Evaluate, print a markdown table, save CSV and a plot."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default="aiauv_gym/AIAUVReach-v0")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--steps", type=int, default=600, help="max steps per episode")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--model", type=Path, action="append", default=[])
    p.add_argument("--skip", nargs="*", default=[], help="policy names to leave out")
    p.add_argument("--out", type=Path, default=Path("runs/evaluation"))
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.seed, args.seed + args.episodes))
    rows, curves = [], {}
    for filtered in (False, True):
        env = gym.make(args.env_id, max_episode_steps=args.steps)
        env = SafetyFilter(env) if filtered else env
        for name, policy in policies(env, args.model).items():
            if name in args.skip or (filtered and name.startswith("reference")):
                continue  # the reference controllers hold the barriers themselves
            res = run_episodes(env, policy, seeds)
            curves[f"{name}{' +filter' if filtered else ''}"] = res.pop("curves")
            rows.append({"policy": name, "filter": filtered, **res})
    _print_table(rows)
    with (args.out / "evaluation.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    _plot(curves, args.out / "evaluation.png")
    return rows


def _print_table(rows: list[dict[str, object]]) -> None:
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for r in rows:
        cells = [f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c]) for c in COLUMNS]
        print("| " + " | ".join(cells) + " |")


def _plot(curves: dict[str, list[list[float]]], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for name, runs in curves.items():
        ax.plot(0.1 * np.arange(len(runs[0])), runs[0], label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("end-effector position error [m] (first episode)")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
