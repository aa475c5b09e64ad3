"""Search hard for action sequences that make the safety filter violate a barrier.

Every adversary of :mod:`aiauv_gym.wrappers.falsifier` on both env ids, in every
filter mode (and without the filter, to show the attacks are real), with the
obstacle as sampled and placed just outside the start. Prints one row per run and
the lowest barrier per kind over every model substep; writes JSON and a Markdown
table.

    python benchmarks/falsify_filter.py --out runs/falsify            # full search
    python benchmarks/falsify_filter.py --quick                       # a minute
    python benchmarks/falsify_filter.py --robust --current 0.3 45     # robust=True in a current
    python benchmarks/falsify_filter.py --robust --noise 1 --quick    # ... on a sensed state

``--noise k``: the env's navigation noise (``DEFAULT_SENSOR_NOISE``) times k, and the
filter acting on the estimated state (``feedback="estimated"``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, finite_float, nonnegative_int, positive_int
from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE, ObservationNoise
from aiauv_gym.wrappers import SafetyFilter
from aiauv_gym.wrappers.falsifier import ADVERSARIES, KINDS, attack

ENV_IDS = ("aiauv_gym/AIAUVReach-v1", "aiauv_gym/AIAUVStationKeeping-v1")
MODES = ("single", "hierarchical", "none")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--seeds", type=positive_int, default=8, help="episodes (seeds) per case")
    parser.add_argument("--steps", type=positive_int, default=300, help="steps per episode")
    parser.add_argument(
        "--shooting-seeds", type=nonnegative_int, default=2, help="seeds of the shooting adversary"
    )
    parser.add_argument(
        "--shooting-steps", type=positive_int, default=60, help="steps of the shooting adversary"
    )
    parser.add_argument(
        "--adversaries",
        nargs="*",
        choices=list(ADVERSARIES),
        default=list(ADVERSARIES),
        help="adversaries to run",
    )
    parser.add_argument(
        "--modes", nargs="*", choices=MODES, default=list(MODES), help="filter modes to attack"
    )
    parser.add_argument(
        "--envs", nargs="*", choices=list(ENV_IDS), default=list(ENV_IDS), help="env ids"
    )
    parser.add_argument("--quick", action="store_true", help="2 seeds x 40 steps, no shooting")
    parser.add_argument("--out", type=Path, default=Path("runs/falsify"), help="output folder")
    parser.add_argument("--robust", action="store_true", help="SafetyFilter(robust=True)")
    parser.add_argument(
        "--current",
        nargs=2,
        type=finite_float,
        metavar=("SPEED", "DEG"),
        help="constant horizontal current: speed [m/s] and direction [deg]",
    )
    parser.add_argument(
        "--noise",
        type=finite_float,
        default=0.0,
        help="sensor noise: DEFAULT_SENSOR_NOISE times this, feedback='estimated' (0: none)",
    )
    args = parser.parse_args()
    if args.noise < 0:
        parser.error(f"--noise must be >= 0, got {args.noise}")
    if args.quick:
        args.seeds, args.steps = 2, 40
        args.adversaries = [a for a in args.adversaries if a != "shooting"]
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (env_id, mode, adv, near)
        for env_id in args.envs
        for mode in args.modes
        for adv in args.adversaries
        for near in (False, True)
        if not (adv == "shooting" and near)
    ]
    rows = []
    start = time.perf_counter()
    for env_id, mode, adv, near in tqdm(jobs, desc="falsifier"):
        kwargs = {}
        if args.current is not None:
            speed, deg = args.current[0], math.radians(args.current[1])
            kwargs["current"] = (speed * math.cos(deg), speed * math.sin(deg), 0.0)
        if args.noise > 0:
            std = {k: args.noise * v for k, v in DEFAULT_SENSOR_NOISE.std.items()}
            kwargs.update(observation_noise=ObservationNoise(std=std), feedback="estimated")
        env = gym.make(env_id, action_mode="inputs", **kwargs)
        if mode != "none":
            env = SafetyFilter(env, mode=mode, robust=args.robust)
        shoot = adv == "shooting"
        seeds = range(args.shooting_seeds if shoot else args.seeds)
        steps = args.shooting_steps if shoot else args.steps
        t0 = time.perf_counter()
        res = attack(env, adv, seeds, steps, obstacle_near_start=near)
        res.update(env=env_id.split("/")[1], mode=mode, near_start=near)
        res["wall_s"] = time.perf_counter() - t0
        rows.append(res)
        low = min(res["min_barrier"].values())
        tqdm.write(
            f"{res['env']:26s} {mode:12s} {adv:24s} near={near!s:5s} steps={res['steps']:5d} "
            f"min h={low:+.4f} violations={res['violations']} uncertified={res['uncertified']}"
        )
    filtered = [r for r in rows if r["mode"] != "none"]
    summary = {
        "filtered_steps": sum(r["steps"] for r in filtered),
        "filtered_violations": sum(r["violations"] for r in filtered),
        "filtered_uncertified": sum(r["uncertified"] for r in filtered),
        "lowest_filtered": {k: min(r["min_barrier"][k] for r in filtered) for k in KINDS}
        if filtered
        else {},
        "wall_s": time.perf_counter() - start,
        "args": {k: str(v) for k, v in vars(args).items()},
    }
    (args.out / "falsify.json").write_text(json.dumps({"summary": summary, "runs": rows}, indent=1))
    lines = [
        "| env | mode | adversary | obstacle | steps | min h obstacle [m] | min h index | "
        "min h joints [rad] | violating steps | uncertified | rungs |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        mb = r["min_barrier"]
        rungs = ", ".join(f"{k} {v}" for k, v in sorted(r["rung_counts"].items()))
        lines.append(
            f"| {r['env']} | {r['mode']} | {r['adversary']} | "
            f"{'near start' if r['near_start'] else 'sampled'} | {r['steps']} | "
            f"{mb['obstacle']:+.4f} | {mb['actuation_index']:+.4f} | {mb['joint_limits']:+.4f} | "
            f"{r['violations']} | {r['uncertified']} | {rungs or '-'} |"
        )
    (args.out / "falsify.md").write_text("\n".join(lines) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
