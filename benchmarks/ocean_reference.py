"""The reference controller in a current: success and violations, with and without the estimator.

``ReferencePolicy(env, "hierarchical")`` drives Reach (``action_mode="inputs"``, no
safety filter, full 600-step episodes) in currents the nominal model does not know,
with three models of the ocean: ``none`` (still water, today's controller),
``observer`` (the online :class:`~aiauv_gym.control.disturbance.DisturbanceObserver`)
and ``oracle`` (the env's true current handed to the model: what a perfect
estimate gives); ``+attitude`` adds the base-attitude hold
(``ReferencePolicy(..., base_attitude=True)``). Episode ``i`` (seed ``i``) has its current along
``45 deg * (i mod 8)``, so 8 or more episodes cover the 8 horizontal directions.
Reported per condition and mode: successes (``is_success`` at the end), episodes
with a violating step (any barrier < 0 at a control sample), violating steps, the
lowest barrier, and for the observer the current error at the end and the time
until it stays within 0.02 m/s. Every episode is appended to OUT/episodes.jsonl as it
ends (``--resume`` runs only the missing ones, ``--episodes 0`` only summarises);
writes the summary JSON and, with ``--docs``, the table into docs/ocean.md between
its markers.

    python benchmarks/ocean_reference.py --episodes 20 --workers 2 --out runs/ocean --docs
"""

from __future__ import annotations

import argparse
import json
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import gymnasium as gym
import numpy as np

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, positive_int
from aiauv_gym.control import ThesisGains
from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE
from aiauv_gym.model import VehicleParams
from aiauv_gym.model.current import GaussMarkovCurrent
from baselines import ReferencePolicy
from baselines.policies import DISTURBANCE_GAINS, MISMATCH_OBSERVER

ENV = "aiauv_gym/AIAUVReach-v1"
SPEED = 0.25
"""Current speed of every current condition [m/s]."""


def direction(i: int) -> float:
    """Horizontal current direction of episode ``i`` [rad]: 45 deg steps."""
    return math.radians(45.0 * (i % 8))


def mismatch(f: float) -> VehicleParams:
    """Plant with masses and added mass ``1 + f`` times, damping and thrust ``1 - f`` times."""
    return VehicleParams.eelume().perturbed(
        mass=1 + f, added_mass=1 + f, damping=1 - f, thruster_gains=1 - f
    )


CONDITIONS = {
    "0.25 m/s, 8 directions": {"episodes": 20},
    "0.25 m/s + mismatch +15 %": {"episodes": 8, "mismatch": 0.15},
    "0.25 m/s + mismatch -15 %": {"episodes": 8, "mismatch": -0.15},
    "Gauss-Markov, mean 0.25 m/s": {"episodes": 8, "gauss_markov": True},
    "0.25 m/s + sensor noise (estimated state)": {"episodes": 8, "noise": True},
    "still water + mismatch +15 %": {"episodes": 8, "mismatch": 0.15, "current": False},
    "still water + mismatch -15 %": {"episodes": 8, "mismatch": -0.15, "current": False},
    "0.25 m/s + mismatch +20 %": {"episodes": 4, "mismatch": 0.2},
    "0.25 m/s + mismatch -20 %": {"episodes": 4, "mismatch": -0.2},
    "still water + sensor noise (estimated state)": {
        "episodes": 4,
        "noise": True,
        "current": False,
    },
    "still water": {"episodes": 4, "current": False},
}
"""Per condition its episode count (run in this order, the goal's conditions first)."""
ORACLE = ("0.25 m/s, 8 directions", "0.25 m/s + mismatch +15 %")
"""Conditions also run with the true current handed to the controller (first 8 seeds)."""
ORACLE_EPISODES = 8
MODES = (
    "none",
    "none+attitude",
    "observer",
    "observer+attitude",
    "observer+gains",
    "observer+gains+inertia",
    "observer+attitude+gains",
    "oracle",
)
"""The controller's ocean model, ``+attitude`` with ``base_attitude=True``, ``+gains``
with the observer options :data:`baselines.policies.MISMATCH_OBSERVER` (thrust gains,
fast residual), ``+inertia`` with those and an inertia factor, ``+rateaware`` with
the rate-aware barrier rows (``barrier_rows="rate_aware"``), ``+robust<mu>`` with those
rows robust to a relative acceleration error mu (``row_uncertainty=mu``), ``+bound`` with
the barrier rows carried down the hierarchy at their bounds (``carry_barriers="bound"``);
a mode may also end in
``+tightening<value>`` (the barriers' tightening, e.g. ``+tightening0.02``), ``+baseweight<value>``
(the base tasks' weight, the thesis's 10 otherwise)."""
EXTRAS = ("attitude", "gains", "inertia", "rateaware", "bound")


def mode_type(text: str) -> str:
    """A mode: ``none``, ``observer`` or ``oracle``, then ``+attitude``, ``+gains``
    (observer only) or ``+tightening<value>`` extras (an ``argparse`` type)."""
    disturbance, *extras = text.split("+")
    if disturbance not in ("none", "observer", "oracle"):
        raise argparse.ArgumentTypeError(
            f"mode must start with none, observer or oracle, got {text!r}"
        )
    for extra in extras:
        for prefix in ("tightening", "robust", "baseweight"):
            if extra.startswith(prefix):
                try:
                    value = float(extra[len(prefix) :])
                except ValueError:
                    value = -1.0
                if not (math.isfinite(value) and value >= 0):
                    raise argparse.ArgumentTypeError(f"bad {prefix} in mode {text!r}")
                if prefix == "robust" and "rateaware" not in extras:
                    raise argparse.ArgumentTypeError(f"+robust needs +rateaware: {text!r}")
        if extra.startswith(("tightening", "robust", "baseweight")):
            continue
        if extra not in EXTRAS or (
            extra not in ("attitude", "rateaware", "bound") and disturbance != "observer"
        ):
            raise argparse.ArgumentTypeError(f"unknown extra {extra!r} in mode {text!r}")
    return text


def env_kwargs(spec: dict, i: int) -> dict:
    """Reach keyword arguments of episode ``i`` of a condition."""
    kw: dict = {"action_mode": "inputs"}
    psi = direction(i)
    if spec.get("gauss_markov"):
        kw["current"] = GaussMarkovCurrent(mean_speed=SPEED, mean_direction=psi)
    elif spec.get("current", True):
        kw["current"] = (SPEED * math.cos(psi), SPEED * math.sin(psi), 0.0)
    if "mismatch" in spec:
        kw["plant_params"] = mismatch(spec["mismatch"])
    if spec.get("noise"):
        kw.update(observation_noise=DEFAULT_SENSOR_NOISE, feedback="estimated")
    return kw


def observer_options(extras: list[str]) -> dict | None:
    """The observer keyword arguments of a mode's extras (``None``: the defaults)."""
    if "gains" not in extras and "inertia" not in extras:
        return None
    return {**MISMATCH_OBSERVER, "inertia": "inertia" in extras}


def episode(args: tuple[str, str, int]) -> dict:
    """One seeded episode of ``condition`` with the controller's ``mode``."""
    condition, mode, i = args
    env = gym.make(ENV, **env_kwargs(CONDITIONS[condition], i))
    disturbance, *extras = mode.split("+")
    gains = row_uncertainty = None
    tightening, weights = None, None
    for extra in extras:
        if extra.startswith("tightening"):
            tightening = float(extra[len("tightening") :])
        if extra.startswith("baseweight"):
            w = ThesisGains().weights
            weights = (w[0], w[1], float(extra[len("baseweight") :]), w[3])
        if extra.startswith("robust"):
            row_uncertainty = float(extra[len("robust") :])
    if tightening is not None or weights is not None:
        if tightening is None:  # ReferencePolicy's default for this disturbance mode
            tightening = (ThesisGains() if disturbance == "none" else DISTURBANCE_GAINS).tightening
        gains = ThesisGains(
            tightening=tightening,
            **({} if weights is None else {"weights": weights}),
        )
    policy = ReferencePolicy(
        env,
        "hierarchical",
        disturbance=disturbance,
        base_attitude="attitude" in extras,
        gains=gains,
        observer=observer_options(extras),
        barrier_rows="rate_aware" if "rateaware" in extras else "ecbf",
        row_uncertainty=row_uncertainty,
        carry_barriers="bound" if "bound" in extras else "value",
    )
    obs, _ = env.reset(seed=i)
    base = env.unwrapped
    lowest, violating, errors = math.inf, 0, []
    start = time.perf_counter()
    while True:
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        lowest = min(lowest, info["min_barrier"])
        violating += int(info["min_barrier"] < 0.0)
        est = policy.estimate()
        if est is not None:
            errors.append(float(np.linalg.norm(est.current - base.current_velocity)))
        if term or trunc:
            break
    out = {
        "condition": condition,
        "mode": mode,
        "seed": i,
        "success": bool(info["is_success"]),
        "violating_steps": violating,
        "min_barrier": lowest,
        "final_ee_error": float(info["ee_position_error"]),
        "wall_s": time.perf_counter() - start,
    }
    if errors:
        err = np.array(errors)
        above = np.nonzero(err > 0.02)[0]
        out["current_error_final"] = float(err[-1])
        out["current_within_0.02_after_s"] = (
            float((above[-1] + 2) * base.dt) if len(above) else base.dt
        )
    env.close()
    return out


def summarise(rows: list[dict]) -> list[dict]:
    """Per (condition, mode): counts and extremes."""
    out = []
    for condition in CONDITIONS:
        for mode in dict.fromkeys([*MODES, *(r["mode"] for r in rows)]):
            sel = [r for r in rows if r["condition"] == condition and r["mode"] == mode]
            if not sel:
                continue
            s = {
                "condition": condition,
                "mode": mode,
                "episodes": len(sel),
                "success": sum(r["success"] for r in sel),
                "violating_episodes": sum(r["violating_steps"] > 0 for r in sel),
                "violating_steps": sum(r["violating_steps"] for r in sel),
                "min_barrier": min(r["min_barrier"] for r in sel),
            }
            if "current_error_final" in sel[0]:
                s["current_error_final_median"] = float(
                    np.median([r["current_error_final"] for r in sel])
                )
                s["current_within_0.02_after_s_median"] = float(
                    np.median([r["current_within_0.02_after_s"] for r in sel])
                )
            out.append(s)
    return out


def table(summary: list[dict]) -> str:
    """The markdown table of :func:`summarise`."""
    lines = [
        "| condition | controller's ocean | success | episodes with a violating step "
        "| violating steps | lowest barrier | current error at the end (median) [m/s] "
        "| within 0.02 m/s after (median) [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        err = s.get("current_error_final_median")
        t02 = s.get("current_within_0.02_after_s_median")
        lines.append(
            f"| {s['condition']} | {s['mode']} | {s['success']} of {s['episodes']} "
            f"| {s['violating_episodes']} | {s['violating_steps']} | {s['min_barrier']:.3f} "
            f"| {'-' if err is None else f'{err:.4f}'} | {'-' if t02 is None else f'{t02:.1f}'} |"
        )
    return "\n".join(lines)


BEGIN = "<!-- {name} table: begin -->"
END = "<!-- {name} table: end -->"
TABLES = (
    "ocean_reference",
    "ocean_reference mismatch",
    "ocean_reference rate_aware",
    "ocean_reference robust_rows",
    "ocean_reference bound",
    "ocean_reference recommended",
    "ocean_reference recommended 60",
)
"""The tables of docs/ocean.md this script writes (``--table``): the full one, the
mismatch before/after one, the rate-aware barrier rows' one, the robust rows' one, the
one with the barrier rows carried at their bounds, the recommended configuration's
and its 60-episode check."""


def write_docs(text: str, path: Path, name: str = "ocean_reference") -> None:
    """Replace the table between the ``name`` markers (:data:`BEGIN`, :data:`END`)."""
    begin, end = BEGIN.format(name=name), END.format(name=name)
    doc = path.read_text()
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument("--episodes", type=positive_int, default=None, help="override every count")
    parser.add_argument(
        "--conditions",
        nargs="*",
        choices=list(CONDITIONS),
        default=list(CONDITIONS),
        help="conditions to run",
    )
    parser.add_argument(
        "--modes",
        nargs="*",
        type=mode_type,
        default=["none", "observer"],
        help="modes (MODES: none, observer, oracle, then +attitude, +gains, +rateaware, ...)",
    )
    parser.add_argument(
        "--no-oracle", action="store_true", help="skip the true-current (oracle) runs"
    )
    parser.add_argument("--workers", type=positive_int, default=1, help="worker processes")
    parser.add_argument("--out", type=Path, default=Path("runs/ocean"), help="output folder")
    parser.add_argument("--docs", action="store_true", help="write the table into docs/ocean.md")
    parser.add_argument(
        "--table", choices=TABLES, default=TABLES[0], help="which table of docs/ocean.md"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the episodes of OUT/episodes.jsonl, run the rest",
    )
    args = parser.parse_args()
    jobs = []
    for condition in args.conditions:
        n = CONDITIONS[condition]["episodes"] if args.episodes is None else args.episodes
        jobs += [(condition, mode, i) for mode in args.modes for i in range(n)]
        if condition in ORACLE and not args.no_oracle:
            jobs += [(condition, "oracle", i) for i in range(min(n, ORACLE_EPISODES))]
    start = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "episodes.jsonl"
    rows = [json.loads(line) for line in log.read_text().splitlines()] if args.resume else []
    done = {(r["condition"], r["mode"], r["seed"]) for r in rows}
    todo = [job for job in jobs if job not in done]
    with log.open("a" if args.resume else "w") as f:
        if args.workers > 1:
            with ProcessPoolExecutor(args.workers) as pool:
                results = pool.map(episode, todo)
                for row in results:
                    f.write(json.dumps(row) + "\n")
                    f.flush()
                    rows.append(row)
        else:
            for job in todo:
                row = episode(job)
                f.write(json.dumps(row) + "\n")
                f.flush()
                rows.append(row)
    summary = summarise(rows)
    text = table(summary)
    print(text)
    print(f"{len(rows)} episodes ({len(todo)} run now in {time.perf_counter() - start:.0f} s)")
    (args.out / "ocean_reference.json").write_text(
        json.dumps({"episodes": rows, "summary": summary}, indent=1)
    )
    if args.docs:
        write_docs(text, Path(__file__).resolve().parents[1] / "docs" / "ocean.md", args.table)


if __name__ == "__main__":
    main()
