"""How much does the safety filter change safe behaviour? (minimal intervention)

On the same seeded episodes with and without the filter: success, return,
intervention rate (a step whose input changes by more than 1e-3 of the input limit),
mean relative correction, the rungs used, and two step indices per episode: the
first step the filter corrected and (unfiltered) the first violating step.

Policies, by action mode:

* ``"inputs"`` mode: ``reference`` (the hierarchical QP controller), ``small_random``
  (Gaussian, sigma = 0.02 of the range: 1 N, 1 N m) and ``random`` (uniform);
* ``"task"`` mode (the env's default; the action is an end-effector set-point offset
  tracked by the CLF-ECBF QP): ``task_linear`` (``a = -10 error``,
  :class:`baselines.LinearTaskPolicy`), ``task_small_random`` (sigma = 0.02 of the
  range: 2 mm set-point offsets) and ``task_random`` (uniform).

    python benchmarks/filter_permissiveness.py --seeds 10 --steps 600
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.registration import ENV_IDS
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.safety_filter import MODES as FILTER_MODES
from baselines import LinearTaskPolicy, ReferencePolicy

POLICIES = (
    "reference",
    "small_random",
    "random",
    "task_linear",
    "task_small_random",
    "task_random",
)


def run(env_id: str, policy: str, filtered: bool, mode: str, seed: int, steps: int) -> dict:
    task = policy.startswith("task_")
    env = gym.make(env_id, action_mode="task" if task else "inputs", max_episode_steps=steps)
    if filtered:
        env = SafetyFilter(env, mode=mode)
    ref = ReferencePolicy(env, "hierarchical") if policy == "reference" else None
    linear = LinearTaskPolicy(env) if policy == "task_linear" else None
    dim = env.action_space.shape[0]
    rng = np.random.default_rng(1000 + seed)
    obs, info = env.reset(seed=seed)
    total, success, lowest = 0.0, False, np.inf
    first_correction = first_violation = None
    for k in range(steps):
        if ref is not None:
            action, _ = ref.predict(obs, deterministic=True)
        elif linear is not None:
            action, _ = linear.predict(obs)
        elif policy.endswith("small_random"):
            action = np.clip(rng.normal(0.0, 0.02, dim), -1, 1)
        else:
            action = rng.uniform(-1.0, 1.0, dim)
        obs, reward, term, trunc, info = env.step(np.asarray(action, np.float32))
        total += float(reward)
        success = bool(info["is_success"])
        lowest = min(lowest, info["min_barrier"])
        if first_violation is None and info["min_barrier"] < 0.0:
            first_violation = k
        if filtered and first_correction is None and info["safety"]["intervened"]:
            first_correction = k
        if term or trunc:
            break
    out = {
        "return": total,
        "success": success,
        "min_barrier": lowest,
        "first_correction": first_correction,
        "first_violation": first_violation,
    }
    if filtered:
        out.update(info["safety_episode"])
    return out


def _median_step(rows: list[dict], key: str) -> dict:
    """Median over the episodes where it happened, and in how many it did."""
    hits = [r[key] for r in rows if r[key] is not None]
    return {"median": float(np.median(hits)) if hits else None, "episodes": len(hits)}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument(
        "--env", choices=list(ENV_IDS), default="aiauv_gym/AIAUVReach-v1", help="env id"
    )
    parser.add_argument("--seeds", type=positive_int, default=10, help="episodes per case")
    parser.add_argument("--steps", type=positive_int, default=600, help="steps per episode")
    parser.add_argument(
        "--mode", choices=FILTER_MODES, default="single", help="the SafetyFilter's mode"
    )
    parser.add_argument(
        "--policies", nargs="*", default=list(POLICIES), choices=POLICIES, help="policies"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("runs/permissiveness.json"), help="output JSON"
    )
    args = parser.parse_args()
    results = {}
    t0 = time.perf_counter()
    for policy in args.policies:
        for filtered in (False, True):
            rows = [
                run(args.env, policy, filtered, args.mode, s, args.steps)
                for s in tqdm(range(args.seeds), desc=f"{policy} filter={filtered}")
            ]
            agg = {
                "success_rate": float(np.mean([r["success"] for r in rows])),
                "mean_return": float(np.mean([r["return"] for r in rows])),
                "min_barrier": float(min(r["min_barrier"] for r in rows)),
                "action_mode": "task" if policy.startswith("task_") else "inputs",
                "first_violation": _median_step(rows, "first_violation"),
            }
            if filtered:
                steps = sum(r["steps"] for r in rows)
                agg["intervention_rate"] = sum(r["interventions"] for r in rows) / steps
                agg["mean_relative_correction"] = float(
                    np.mean([r["mean_relative_correction"] for r in rows])
                )
                agg["first_correction"] = _median_step(rows, "first_correction")
                agg["uncertified_steps"] = sum(r["uncertified_steps"] for r in rows)
                rungs: dict[str, int] = {}
                for r in rows:
                    for k, v in r["rung_counts"].items():
                        rungs[k] = rungs.get(k, 0) + v
                agg["rung_counts"] = rungs
            results[f"{policy}|{'filter' if filtered else 'raw'}"] = agg
            print(policy, "filter" if filtered else "raw", json.dumps(agg))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"env": args.env, "seeds": args.seeds, "steps": args.steps, "mode": args.mode}
    meta["wall_s"] = time.perf_counter() - t0
    args.out.write_text(json.dumps({"meta": meta, "results": results}, indent=1))


if __name__ == "__main__":
    main()
