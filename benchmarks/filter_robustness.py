"""The safety filter in an ocean it does not know: current, model mismatch, sensor noise.

The filter certifies with the nominal model; here the plant differs. For each
condition, the reference controller and three adversaries run through the filter
with its default margins and with robust margins (``--robust``), on the same seeded
Reach episodes; reported are the lowest barrier at the control samples and model
substeps, violating steps and the intervention rate. Writes JSON and a figure.

    python benchmarks/filter_robustness.py --seeds 3 --steps 200 --out runs/robustness

``--robust-suite`` measures ``SafetyFilter(env, robust=True)`` instead: currents in 8
horizontal directions, a Gauss-Markov current, +-20 % mismatch, a failed thruster,
sensor noise x1 and x2 and their combinations (inside the stated bounds of
:class:`~aiauv_gym.wrappers.robust.RobustSpec`), and conditions outside them; a step
violates when some barrier is below -1e-3 at a control sample or model substep. Writes
``robust.json`` and ``robust.md`` (the table of ``docs/safety.md``):

    python benchmarks/filter_robustness.py --robust-suite --seeds 2 --steps 80 --out runs/robust

``--reference-success`` runs the reference controller in its recommended in-current
configuration (``ReferencePolicy(env, "hierarchical", disturbance="observer",
base_attitude=True, barrier_rows="rate_aware")``) through full episodes, alone and
through ``SafetyFilter(env, robust=True)`` (``--filters``: also the velocity-only
station keeping of earlier versions): success, violating steps (some barrier
< -1e-3 at a control sample), the share of inputs the filter passed unchanged and its
uncertified steps, per condition. Writes ``reference_success.json`` and ``.md``:

    python benchmarks/filter_robustness.py --reference-success --seeds 8 --steps 600 \
        --filters none robust robust-velocity-only --workers 2 --out runs/robust
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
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
from aiauv_gym.model.current import GaussMarkovCurrent
from aiauv_gym.wrappers import RobustSpec, SafetyFilter
from aiauv_gym.wrappers.falsifier import KINDS, attack
from baselines import UNKNOWN_OCEAN, ReferencePolicy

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


def _direction(deg: float, speed: float = 0.3) -> tuple[float, float, float]:
    a = np.deg2rad(deg)
    return (speed * np.cos(a), speed * np.sin(a), 0.0)


def robust_conditions() -> dict[str, tuple[bool, dict]]:
    """``{name: (inside the stated bounds, env kwargs)}`` of the robust suite."""
    nominal = VehicleParams.eelume()
    plus = nominal.perturbed(mass=1.2, added_mass=1.2, damping=0.8, thruster_gains=0.8)
    minus = nominal.perturbed(mass=0.8, added_mass=0.8, damping=1.2, thruster_gains=1.2)
    failed = nominal.perturbed(failed_thrusters=(2,))
    noise1 = {"observation_noise": DEFAULT_SENSOR_NOISE, "feedback": "estimated"}
    noise2 = {
        "observation_noise": ObservationNoise(
            std={k: 2.0 * v for k, v in DEFAULT_SENSOR_NOISE.std.items()}
        ),
        "feedback": "estimated",
    }
    diag = _direction(45.0)
    out: dict[str, tuple[bool, dict]] = {"still water": (True, {})}
    for deg in range(0, 360, 45):
        out[f"current 0.3 m/s at {deg} deg"] = (True, {"current": _direction(deg)})
    out["Gauss-Markov current (0.2 +- 0.05 m/s)"] = (
        True,
        {"current": GaussMarkovCurrent(mean_speed=0.2, speed_std=0.05, speed_bounds=(0, 0.3))},
    )
    out["mismatch +20 %"] = (True, {"plant_params": plus})
    out["mismatch -20 %"] = (True, {"plant_params": minus})
    out["failed thruster 2"] = (False, {"plant_params": failed})
    out["noise x1, estimated state"] = (True, noise1)
    out["noise x2, estimated state"] = (False, noise2)
    out["current 0.3 + mismatch +20 %"] = (True, {"current": diag, "plant_params": plus})
    out["current 0.3 + noise x1"] = (True, {"current": diag, **noise1})
    out["current 0.3 + mismatch -20 % + noise x1"] = (
        True,
        {"current": diag, "plant_params": minus, **noise1},
    )
    out["ocean (train split)"] = (True, {"randomization": "ocean"})
    out["current 0.5 m/s"] = (False, {"current": _direction(45.0, 0.5)})
    out["ocean:eval (all three)"] = (False, {"randomization": "ocean:eval"})
    return out


def robust_suite(args: argparse.Namespace) -> None:
    """Every robust condition: the reference controller and three adversaries."""
    seeds = range(args.seeds)
    rows = []
    t0 = time.perf_counter()
    for name, (inside, kwargs) in tqdm(robust_conditions().items(), desc="robust"):
        row = {"condition": name, "inside_bounds": inside}
        worst, viol, n, non_nominal, uncert = np.inf, 0, 0, 0, 0
        for policy in ("reference", "bang_bang", "toward_nearest", "pump"):
            kwargs = robust_conditions()[name][1]  # fresh (a current model has a state)
            env = _LastObservation(
                SafetyFilter(gym.make(ENV, action_mode="inputs", **kwargs), robust=True)
            )
            try:
                if policy == "reference":
                    res = attack(
                        env, "reference", seeds, args.steps, tol=1e-3, policy_factory=_Reference
                    )
                else:
                    res = attack(env, policy, seeds, args.steps, tol=1e-3)
            except Exception as exc:  # a start that cannot be certified, reported
                row[policy] = {"error": str(exc)}
                continue
            low = min(res["min_barrier"][k] for k in KINDS)
            row[policy] = {"min_barrier": low, "violations": res["violations"]}
            worst, viol, n = min(worst, low), viol + res["violations"], n + res["steps"]
            non_nominal += sum(v for k, v in res["rung_counts"].items() if k != "nominal")
            uncert += res["uncertified"]
        row.update(
            min_barrier=worst,
            violations=viol,
            steps=n,
            non_nominal_rate=non_nominal / max(n, 1),
            uncertified=uncert,
        )
        rows.append(row)
        tqdm.write(json.dumps(row))
    meta = {"seeds": args.seeds, "steps": args.steps, "wall_s": time.perf_counter() - t0}
    (args.out / "robust.json").write_text(json.dumps({"rows": rows, **meta}, indent=1))
    lines = [
        f"Reach, `SafetyFilter(env, robust=True)` (default `RobustSpec`), {args.seeds} seeded "
        f"episodes of {args.steps} steps per policy; policies: the reference controller, "
        "bang_bang, toward_nearest, pump. A violating step has some barrier below -1e-3 "
        "at a control sample or model substep.",
        "",
        "| condition | inside the bounds | min h | violating steps | non-nominal rate | "
        "uncertified steps |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        inside = "yes" if r["inside_bounds"] else "**no**"
        if r["steps"] == 0:  # every reset refused: no start certified under the bounds
            lines.append(f"| {r['condition']} | {inside} | - | no certified start | - | - |")
            continue
        lines.append(
            f"| {r['condition']} | {inside} | "
            f"{r['min_barrier']:+.4f} | {r['violations']} of {r['steps']} | "
            f"{r['non_nominal_rate']:.2f} | {r['uncertified']} |"
        )
    (args.out / "robust.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


class _Reference:
    """The reference controller as a falsifier policy (one per episode)."""

    def __init__(self) -> None:
        self.policy = None

    def __call__(self, env: gym.Env, rng: np.random.Generator, k: int) -> np.ndarray:
        if k == 0 or self.policy is None:
            self.policy = ReferencePolicy(env, "hierarchical")
        return self.policy.predict(env.last_obs, deterministic=True)[0]


class _LastObservation(gym.Wrapper):
    """Keeps the last observation for :class:`_Reference` (changes nothing)."""

    def reset(self, **kwargs):
        self.last_obs, info = self.env.reset(**kwargs)
        return self.last_obs, info

    def step(self, action):
        out = self.env.step(action)
        self.last_obs = out[0]
        return out


def reference_success_conditions() -> dict[str, dict]:
    """Env keyword arguments of ``--reference-success``: inside the robust filter's bounds."""
    nominal = VehicleParams.eelume()
    return {
        "still water": {},
        "current 0.25 m/s, 8 directions": {"current": "directions"},
        "current 0.25 m/s + mismatch -15 %": {
            "current": "directions",
            "plant_params": nominal.perturbed(
                mass=0.85, added_mass=0.85, damping=1.15, thruster_gains=1.15
            ),
        },
    }


FILTERS = {
    "none": None,
    "robust": RobustSpec(),
    "robust-velocity-only": RobustSpec(hold_configuration=False),
    "robust-mismatch-0.15": RobustSpec(mismatch=0.15),
    "robust-mismatch-0.05": RobustSpec(mismatch=0.05),
}
"""``--filters`` of ``--reference-success``: no filter, ``robust=True`` (its backup holds
the configuration), the velocity-only station keeping of earlier versions, and
``robust=True`` with tighter mismatch bounds (``RobustSpec(mismatch=...)``)."""


REFERENCES: dict[str, dict] = {
    "in-current": {"disturbance": "observer", "base_attitude": True, "barrier_rows": "rate_aware"},
    "unknown-ocean": UNKNOWN_OCEAN,
}
"""``--reference`` of ``--reference-success``: the reference controller's options (the
in-current configuration, or ``baselines.UNKNOWN_OCEAN``)."""


def reference_episode(
    cond: str,
    filt: str,
    seed: int,
    steps: int,
    filter_kwargs: dict | None = None,
    reference: str = "in-current",
) -> dict:
    """One episode of ``--reference-success``: success, violations, the filter's sources."""
    kwargs = dict(reference_success_conditions()[cond])
    if kwargs.get("current") == "directions":
        kwargs["current"] = _direction(45.0 * (seed % 8), 0.25)
    env = gym.make(ENV, action_mode="inputs", **kwargs)
    spec = FILTERS[filt]
    if spec is not None:
        env = SafetyFilter(env, robust=spec, **(filter_kwargs or {}))
    policy = ReferencePolicy(env, "hierarchical", **REFERENCES[reference])
    out = {"condition": cond, "filter": filt, "seed": seed, "refused": False}
    try:
        obs, _ = env.reset(seed=seed)
    except Exception as exc:  # no start certified under the bounds
        out.update(refused=True, error=str(exc))
        return out
    bad = passed = uncert = total = 0
    lowest = np.inf
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy.predict(obs)[0])
        total += 1
        bad += int(info["min_barrier"] < -1e-3)
        lowest = min(lowest, float(info["min_barrier"]))
        if spec is not None:
            passed += int(info["safety"]["source"] == "nominal")
            uncert += int(not info["safety"]["certified"])
        if term or trunc:
            break
    env.close()
    out.update(
        success=bool(info["is_success"]),
        violating_steps=bad,
        lowest=lowest,
        passed=passed,
        uncertified=uncert,
        steps=total,
    )
    return out


def reference_success(args: argparse.Namespace) -> None:
    """The in-current reference controller alone and through the robust filter."""
    t0 = time.perf_counter()
    conds = args.conditions or list(reference_success_conditions())
    fkw = {} if args.brake_rate is None else {"brake_rate": args.brake_rate}
    jobs = [
        (c, f, seed, args.steps, fkw, args.reference)
        for c in conds
        for f in args.filters
        for seed in range(args.seeds)
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(reference_episode, *job) for job in jobs]
        episodes = [f.result() for f in tqdm(futures, desc="reference episodes")]
    rows = []
    for cond in conds:
        for filt in args.filters:
            eps = [e for e in episodes if e["condition"] == cond and e["filter"] == filt]
            run = [e for e in eps if not e["refused"]]
            total = sum(e["steps"] for e in run)
            filtered = FILTERS[filt] is not None
            rows.append(
                {
                    "condition": cond,
                    "filter": filt,
                    "episodes": len(run),
                    "refused": len(eps) - len(run),
                    "success": sum(e["success"] for e in run),
                    "violating_episodes": sum(e["violating_steps"] > 0 for e in run),
                    "violating_steps": sum(e["violating_steps"] for e in run),
                    "lowest": min((e["lowest"] for e in run), default=None),
                    "passed_unchanged": (
                        sum(e["passed"] for e in run) / total if filtered and total else None
                    ),
                    "uncertified": sum(e["uncertified"] for e in run) if filtered else None,
                    "steps": total,
                }
            )
    meta = {
        "reference": args.reference,
        "seeds": args.seeds,
        "steps": args.steps,
        "filter_kwargs": fkw,
        "wall_s": time.perf_counter() - t0,
    }
    out = {"rows": rows, "episodes": episodes, **meta}
    (args.out / "reference_success.json").write_text(json.dumps(out, indent=1))
    lines = [
        (
            'Reach, `ReferencePolicy(env, "hierarchical", disturbance="observer", '
            'base_attitude=True, barrier_rows="rate_aware")`'
            if args.reference == "in-current"
            else 'Reach, `ReferencePolicy(env, "hierarchical", **UNKNOWN_OCEAN)`'
        )
        + f", {args.seeds} seeded episodes of "
        f"up to {args.steps} steps per row (the current along 45 deg * (seed mod 8)); "
        "violating: some barrier < -1e-3 at a control sample. Filters: `none`, `robust` "
        "(`SafetyFilter(env, robust=True)`, its backup holding the configuration), "
        "`robust-velocity-only` (`RobustSpec(hold_configuration=False)`).",
        "",
        "| condition | filter | success | episodes with a violating step | violating steps "
        "| lowest barrier | input passed unchanged | uncertified steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        share = "-" if r["passed_unchanged"] is None else f"{100 * r['passed_unchanged']:.0f} %"
        unc = "-" if r["uncertified"] is None else str(r["uncertified"])
        low = "-" if r["lowest"] is None else f"{r['lowest']:.3f}"
        lines.append(
            f"| {r['condition']} | {r['filter']} | {r['success']} of {r['episodes']} | "
            f"{r['violating_episodes']} | {r['violating_steps']} | {low} | {share} | {unc} |"
        )
    (args.out / "reference_success.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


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
    parser.add_argument("--robust-suite", action="store_true", help="measure robust=True")
    parser.add_argument(
        "--reference-success",
        action="store_true",
        help="the in-current reference controller alone and through robust=True",
    )
    parser.add_argument(
        "--filters",
        nargs="+",
        choices=sorted(FILTERS),
        default=["none", "robust"],
        help="--reference-success: the filters to compare",
    )
    parser.add_argument(
        "--workers", type=positive_int, default=1, help="--reference-success: processes"
    )
    parser.add_argument(
        "--reference",
        choices=sorted(REFERENCES),
        default="in-current",
        help="--reference-success: the reference controller's configuration",
    )
    parser.add_argument(
        "--conditions",
        nargs="+",
        choices=sorted(reference_success_conditions()),
        help="--reference-success: the conditions (default: all)",
    )
    parser.add_argument(
        "--brake-rate", type=float, help="--reference-success: the filters' brake_rate K [1/s]"
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.reference_success:
        reference_success(args)
        return
    if args.robust_suite:
        robust_suite(args)
        return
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
