"""The safety filter in an ocean it does not know: current, model mismatch, sensor noise.

The filter certifies with the nominal model; here the plant differs. For each
condition, the reference controller and three adversaries run through the filter
with its default margins and with robust margins (``--robust``), on the same seeded
Reach episodes; reported are the lowest barrier at the control samples and model
substeps, violating steps and the intervention rate. Writes JSON and a figure.

    python benchmarks/filter_robustness.py --seeds 3 --steps 200 --out runs/robustness
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE, ObservationNoise
from aiauv_gym.model import VehicleParams
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.falsifier import KINDS, attack
from baselines import ReferencePolicy

ENV = "aiauv_gym/AIAUVReach-v1"
ROBUST = {"obstacle": 0.05, "actuation_index": 0.02, "joint_limits": 0.1}
"""The robust option measured here: certificate margins per barrier kind [m], [-], [rad]."""


def conditions() -> dict[str, dict]:
    """Env keyword arguments of every condition."""
    nominal = VehicleParams.eelume()
    noise = ObservationNoise(std={k: 2.0 * v for k, v in DEFAULT_SENSOR_NOISE.std.items()})
    return {
        "still water": {},
        "current 0.5 m/s": {"current": (0.5 / np.sqrt(2), 0.5 / np.sqrt(2), 0.0)},
        "mismatch +20 %": {
            "plant_params": nominal.perturbed(
                mass=1.2, added_mass=1.2, damping=0.8, thruster_gains=0.8
            )
        },
        "mismatch -20 %": {
            "plant_params": nominal.perturbed(
                mass=0.8, added_mass=0.8, damping=1.2, thruster_gains=1.2
            )
        },
        "noise x2, estimated state": {"observation_noise": noise, "feedback": "estimated"},
        "ocean:eval (all three)": {"randomization": "ocean:eval"},
    }


def reference_run(env: gym.Env, seeds: range, steps: int) -> dict:
    """The reference controller through ``env``; lowest barrier, violations, interventions."""
    lowest, violations, interventions, total = np.inf, 0, 0, 0
    for seed in seeds:
        policy = ReferencePolicy(env, "hierarchical")
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(policy.predict(obs, deterministic=True)[0])
            total += 1
            lowest = min(lowest, info["min_barrier"])
            violations += int(info["min_barrier"] < -1e-6)
            interventions += int(info["safety"]["intervened"])
            if term or trunc:
                break
    return {
        "min_barrier": lowest,
        "violations": violations,
        "intervention_rate": interventions / total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--seeds", type=positive_int, default=3, help="episodes per case")
    parser.add_argument("--steps", type=positive_int, default=200, help="steps per episode")
    parser.add_argument("--out", type=Path, default=Path("runs/robustness"), help="output folder")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = range(args.seeds)
    rows = []
    t0 = time.perf_counter()
    jobs = [(c, m) for c in conditions() for m in ("default", "robust")]
    for cond, margin in tqdm(jobs, desc="robustness"):
        kwargs = conditions()[cond]
        margins = ROBUST if margin == "robust" else None
        row = {"condition": cond, "margins": margin}
        env = SafetyFilter(gym.make(ENV, action_mode="inputs", **kwargs), margins=margins)
        row["reference"] = reference_run(env, seeds, args.steps)
        worst, viol, inter, n = np.inf, 0, 0, 0
        for adv in ("bang_bang", "toward_nearest", "pump"):
            env = SafetyFilter(gym.make(ENV, action_mode="inputs", **kwargs), margins=margins)
            res = attack(env, adv, seeds, args.steps)
            worst = min(worst, min(res["min_barrier"][k] for k in KINDS))
            viol += res["violations"]
            n += res["steps"]
            inter += sum(v for k, v in res["rung_counts"].items() if k != "nominal")
        row["adversaries"] = {
            "min_barrier": worst,
            "violations": viol,
            "steps": n,
            "non_nominal_rate": inter / n,
        }
        rows.append(row)
        tqdm.write(json.dumps(row))
    (args.out / "robustness.json").write_text(
        json.dumps(
            {
                "rows": rows,
                "robust_margins": ROBUST,
                "seeds": args.seeds,
                "steps": args.steps,
                "wall_s": time.perf_counter() - t0,
            },
            indent=1,
        )
    )
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    names = list(conditions())
    y = np.arange(len(names))
    for ax, who in zip(axes, ("reference", "adversaries"), strict=True):
        for k, (margin, color) in enumerate((("default", "tab:red"), ("robust", "tab:blue"))):
            vals = [
                next(
                    r[who]["min_barrier"]
                    for r in rows
                    if r["condition"] == c and r["margins"] == margin
                )
                for c in names
            ]
            ax.barh(y + 0.2 * (2 * k - 1), vals, height=0.4, color=color, label=f"{margin} margins")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(f"lowest barrier, {who}")
        ax.set_xlabel("min h (m / - / rad)")
    axes[0].set_yticks(y, names)
    axes[0].legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(args.out / "filter_robustness.png", dpi=120)


if __name__ == "__main__":
    main()
