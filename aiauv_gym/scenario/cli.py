"""Command line of the thesis scenario."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from aiauv_gym.cli_types import nonnegative_int
from aiauv_gym.errors import AIAUVError
from aiauv_gym.scenario.config import PACKAGED, ScenarioConfig
from aiauv_gym.scenario.ensemble import run_ensemble, summarize
from aiauv_gym.scenario.metrics import compute_metrics
from aiauv_gym.scenario.plots import (
    plot_comparison,
    plot_inputs,
    plot_overview,
    plot_path_3d,
)
from aiauv_gym.scenario.runner import ALL_CONTROLLERS, CONTROLLERS, run_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m aiauv_gym.scenario",
        description="Run the thesis's 400-s AIAUV scenario with the CLF-ECBF QP controllers "
        "and write figures and metrics.json.",
    )
    p.add_argument("--out", default="runs/scenario", help="output folder (default runs/scenario)")
    p.add_argument(
        "--controller",
        choices=[*ALL_CONTROLLERS, "both", "all"],
        default="both",
        help="'both': the thesis's two unified controllers (hierarchical, n_task); 'all': "
        "those and the decoupled baseline (kinematic task priority, velocity control, "
        "allocation; default both)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time [s] (default: the config's, 400)",
    )
    p.add_argument(
        "--config",
        default=None,
        help=f"scenario JSON file or a packaged name ({', '.join(PACKAGED)}; default thesis)",
    )
    p.add_argument(
        "--ensemble",
        type=int,
        default=0,
        metavar="N",
        help="also run N perturbed starts per controller (base +-1 mm, joints +-1e-3 rad) "
        "and write ensemble.json with the worst case and the spread",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=0,
        help="seed of the ensemble's perturbations (default 0)",
    )
    p.add_argument(
        "--jobs", type=int, default=1, help="worker processes for the ensemble (default 1)"
    )
    p.add_argument(
        "--allow-long",
        action="store_true",
        help="accept runs of more than 200000 control steps",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def _check_args(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Reject bad arguments before anything runs (argparse exits with status 2)."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {args.out!r} is an existing file, not a folder")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        p.error(f"--duration must be a positive finite number of seconds, got {args.duration}")
    if args.ensemble < 0:
        p.error(f"--ensemble must be >= 0, got {args.ensemble}")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")


def main(argv: list[str] | None = None) -> int:
    """Run the scenario; return the process exit code (2 for bad input)."""
    p = _parser()
    args = p.parse_args(argv)
    _check_args(p, args)
    overrides = {} if args.duration is None else {"duration": args.duration}
    try:
        cfg = ScenarioConfig.load(args.config, allow_long=args.allow_long, **overrides)
    except AIAUVError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = {"both": list(CONTROLLERS), "all": list(ALL_CONTROLLERS)}.get(
        args.controller, [args.controller]
    )
    logs, metrics = {}, {}
    for name in names:
        try:
            log = run_scenario(cfg, name, progress=not args.no_progress)
        except AIAUVError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        logs[name] = log
        metrics[name] = compute_metrics(log, cfg)
        log.save(str(out / f"log_{name}.npz"))
        plot_overview(log, cfg, out / f"overview_{name}.png")
        plot_inputs(log, out / f"inputs_{name}.png")
        plot_path_3d(log, cfg, out / f"path3d_{name}.png")
    if cfg.duration > 350.0:
        plot_comparison(logs, out / "comparison_t350.png")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    _summary(metrics, out)
    if args.ensemble:
        runs = run_ensemble(cfg, names, args.ensemble, args.seed, args.jobs)
        ens = summarize(runs)
        ens["_perturbation"] = {
            "n": args.ensemble,
            "seed": args.seed,
            "base_position_m": 1e-3,
            "joint_angles_rad": 1e-3,
        }
        (out / "ensemble.json").write_text(json.dumps(ens, indent=2))
        _ensemble_summary(ens)
    return 0


def _summary(metrics: dict, out: Path) -> None:
    for name, m in metrics.items():
        print(
            f"[{name}] min barrier {min(m['min_barrier'].values()):+.4f}, "
            f"solve median {m['solve_time_ms']['median']:.2f} ms, "
            f"wall {m['wall_time_s']:.1f} s ({m['realtime_factor']:.0f}x real time, "
            f"+ {m['compile_time_s']:.1f} s set-up/compile), fallbacks {m['fallbacks']}"
        )
        for key, label in (
            ("ee_tracking_error_end_of_segment", "tracking error vs p_d(t)"),
            ("reference_lag_end_of_segment", "reference lag p_d - set-point"),
            ("ee_position_error_end_of_segment", "error vs raw set-point"),
        ):
            ends = ", ".join("-" if e is None else f"{1e3 * e:.1f}" for e in m[key])
            print(f"[{name}] {label} at segment ends [mm]: {ends}")
        print(f"[{name}] claims: {m['claims']}")
    print(f"figures, logs and metrics.json written to {out.resolve()}")


def _ensemble_summary(ens: dict) -> None:
    for name, s in ens.items():
        if name.startswith("_"):
            continue
        w = s["worst"]
        print(
            f"[{name}] ensemble of {s['n_runs']}: worst reachable tracking error "
            f"{1e3 * w['worst_reachable_tracking_error']:.1f} mm, EE error 380-400 s "
            f"{s['spread']['ee_position_error_max_380_400']} m, min barrier "
            f"{w['min_barrier']:+.4f}; claims held: {s['claims_held_in_every_run']}"
        )
