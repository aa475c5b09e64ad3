"""Command line of the thesis scenario."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from aiauv_gym.scenario.config import ScenarioConfig
from aiauv_gym.scenario.metrics import compute_metrics
from aiauv_gym.scenario.plots import plot_comparison, plot_overview, plot_path_3d
from aiauv_gym.scenario.runner import CONTROLLERS, run_scenario


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m aiauv_gym.scenario",
        description="Run the thesis's 400-s AIAUV scenario with the CLF-ECBF QP controllers "
        "and write figures and metrics.json.",
    )
    p.add_argument("--out", default="runs/scenario", help="output folder (default runs/scenario)")
    p.add_argument("--controller", choices=[*CONTROLLERS, "both"], default="both")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time [s] (default: the config's, 400)",
    )
    p.add_argument("--config", default=None, help="scenario JSON (default: the packaged one)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the scenario; return the process exit code."""
    args = _parser().parse_args(argv)
    overrides = {} if args.duration is None else {"duration": args.duration}
    cfg = ScenarioConfig.load(args.config, **overrides)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(CONTROLLERS) if args.controller == "both" else [args.controller]
    logs, metrics = {}, {}
    for name in names:
        log = run_scenario(cfg, name, progress=not args.no_progress)
        logs[name] = log
        metrics[name] = compute_metrics(log, cfg)
        log.save(str(out / f"log_{name}.npz"))
        plot_overview(log, cfg, out / f"overview_{name}.png")
        plot_path_3d(log, cfg, out / f"path3d_{name}.png")
    if cfg.duration > 350.0:
        plot_comparison(logs, out / "comparison_t350.png")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    _summary(metrics, out)
    return 0


def _summary(metrics: dict, out: Path) -> None:
    for name, m in metrics.items():
        print(
            f"[{name}] min barrier {min(m['min_barrier'].values()):+.4f}, "
            f"solve median {m['solve_time_ms']['median']:.2f} ms, "
            f"wall {m['wall_time_s']:.1f} s ({m['realtime_factor']:.0f}x real time), "
            f"fallbacks {m['fallbacks']}"
        )
        ends = ", ".join(
            "-" if e is None else f"{1e3 * e:.1f}" for e in m["ee_position_error_end_of_segment"]
        )
        print(f"[{name}] EE position error at segment ends [mm]: {ends}")
    print(f"figures, logs and metrics.json written to {out.resolve()}")
