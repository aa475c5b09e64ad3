"""The reference controller in a current: success and violations, with and without the estimator.

``ReferencePolicy(env, "hierarchical")`` drives Reach (``action_mode="inputs"``, no
safety filter, full 600-step episodes) in currents the nominal model does not know,
with three models of the ocean: ``none`` (still water, today's controller),
``observer`` (the online :class:`~aiauv_gym.control.disturbance.DisturbanceObserver`)
and ``oracle`` (the env's true current handed to the model: what a perfect
estimate gives). Episode ``i`` (seed ``i``) has its current along
``45 deg * (i mod 8)``, so 8 or more episodes cover the 8 horizontal directions.
Reported per condition and mode: successes (``is_success`` at the end), episodes
with a violating step (any barrier < 0 at a control sample), violating steps, the
lowest barrier, and for the observer the current error at the end and the time
until it stays within 0.02 m/s. Writes JSON and, with ``--docs``, the table into
docs/ocean.md between its markers.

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
from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE
from aiauv_gym.model import VehicleParams
from aiauv_gym.model.current import GaussMarkovCurrent
from baselines import ReferencePolicy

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
    "still water": {"episodes": 10, "current": False},
    "0.25 m/s, 8 directions": {"episodes": 20},
    "Gauss-Markov, mean 0.25 m/s": {"episodes": 10, "gauss_markov": True},
    "0.25 m/s + mismatch +15 %": {"episodes": 20, "mismatch": 0.15},
    "0.25 m/s + mismatch -15 %": {"episodes": 20, "mismatch": -0.15},
    "0.25 m/s + mismatch +20 %": {"episodes": 10, "mismatch": 0.2},
    "0.25 m/s + mismatch -20 %": {"episodes": 10, "mismatch": -0.2},
    "0.25 m/s + sensor noise (estimated state)": {"episodes": 10, "noise": True},
}
ORACLE = ("0.25 m/s, 8 directions", "0.25 m/s + mismatch +15 %")
"""Conditions also run with the true current handed to the controller."""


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


def episode(args: tuple[str, str, int]) -> dict:
    """One seeded episode of ``condition`` with the controller's ``mode``."""
    condition, mode, i = args
    env = gym.make(ENV, **env_kwargs(CONDITIONS[condition], i))
    policy = ReferencePolicy(env, "hierarchical", disturbance=mode)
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
        for mode in ("none", "observer", "oracle"):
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


BEGIN = "<!-- ocean_reference table: begin -->"
END = "<!-- ocean_reference table: end -->"


def write_docs(text: str, path: Path) -> None:
    """Replace the table between :data:`BEGIN` and :data:`END` in ``path``."""
    doc = path.read_text()
    head, rest = doc.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=None, help="override every count")
    parser.add_argument("--conditions", nargs="*", default=list(CONDITIONS))
    parser.add_argument("--modes", nargs="*", default=["none", "observer"])
    parser.add_argument("--no-oracle", action="store_true")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("runs/ocean"))
    parser.add_argument("--docs", action="store_true", help="write the table into docs/ocean.md")
    args = parser.parse_args()
    jobs = []
    for condition in args.conditions:
        n = args.episodes or CONDITIONS[condition]["episodes"]
        modes = list(args.modes)
        if condition in ORACLE and not args.no_oracle:
            modes.append("oracle")
        jobs += [(condition, mode, i) for mode in modes for i in range(n)]
    start = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(episode, jobs))
    else:
        rows = [episode(job) for job in jobs]
    summary = summarise(rows)
    text = table(summary)
    print(text)
    print(f"{len(rows)} episodes in {time.perf_counter() - start:.0f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "ocean_reference.json").write_text(
        json.dumps({"episodes": rows, "summary": summary}, indent=1)
    )
    if args.docs:
        write_docs(text, Path(__file__).resolve().parents[1] / "docs" / "ocean.md")


if __name__ == "__main__":
    main()
