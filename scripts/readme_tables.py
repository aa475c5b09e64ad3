"""Write the README's scenario tables and figures from one run of the main job.

    python -m aiauv_gym.scenario --out runs/scenario --ensemble 8
    python scripts/readme_tables.py runs/scenario

reads ``runs/scenario/metrics.json`` (and ``ensemble.json`` if it is there), rewrites
the blocks of ``README.md`` between ``<!-- scenario-table:start -->`` and
``<!-- scenario-table:end -->`` (and the ``scenario-ensemble`` block), and copies the
run's figures and metrics to ``docs/figures/`` so that the README's numbers and
figures come from the same run. ``--check`` only reports whether the README is up
to date with the run (exit status 1 if not).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIGURES = (
    "overview_hierarchical.png",
    "overview_n_task.png",
    "inputs_hierarchical.png",
    "inputs_n_task.png",
    "comparison_t350.png",
    "path3d_hierarchical.png",
)
CONTROLLERS = (("hierarchical", "hierarchical"), ("n_task", "N-task"))


def _mm(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{1e3 * value:.{digits}f}"


def _num(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def segment_table(metrics: dict) -> str:
    """Per segment: reference lag, and per controller tracking error / set-point error."""
    first = metrics[next(iter(metrics))]
    starts = first["segment_start_s"]
    ends = [*starts[1:], first["duration_s"]]
    head = "| segment | reference lag p_d - set-point [mm] |"
    rule = "|---|---:|"
    for key, label in CONTROLLERS:
        if key in metrics:
            head += f" {label}: tracking error vs p_d(t) / to set-point [mm] |"
            rule += "---:|"
    lines = [head, rule]
    notes = {5: ", inside the obstacle", 7: ", out of reach"}
    for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
        reach = first["segment_reachable"][i]
        note = "" if reach else notes.get(i, ", not reachable")
        lag = _mm(first["reference_lag_end_of_segment"][i])
        row = f"| {i + 1} ({a:.0f}-{b:.0f} s{note}) | {lag} |"
        for key, _ in CONTROLLERS:
            if key in metrics:
                m = metrics[key]
                trk, pos = (
                    m["ee_tracking_error_end_of_segment"][i],
                    m["ee_position_error_end_of_segment"][i],
                )
                cell = f"{_mm(trk)} / {_mm(pos)}"
                row += f" **{cell}** |" if reach else f" {cell} |"
        lines.append(row)
    return "\n".join(lines)


def _claims(m: dict) -> str:
    bad = [k for k, v in m["claims"].items() if v is not True]
    return "all" if not bad else "not: " + ", ".join(bad)


def summary_table(metrics: dict) -> str:
    """The run's other headline numbers, one row each."""
    keys = [k for k, _ in CONTROLLERS if k in metrics]

    def worst_att(m: dict) -> str:
        vals = [
            e
            for e, r in zip(
                m["ee_attitude_tracking_error_end_of_segment"], m["segment_reachable"], strict=True
            )
            if r and e is not None
        ]
        return f"{max(vals):.4f}" if vals else "-"

    def fb(m: dict) -> str:
        return str(sum(v for k, v in m["fallbacks"].items() if k != "0"))

    rows = [
        ("worst attitude tracking error at the end of a reachable segment", worst_att),
        (
            "EE tracking error max, 380-400 s [mm]",
            lambda m: _mm(m["ee_position_error_max_380_400"], 2),
        ),
        (
            "base position error max, 380-400 s [m]",
            lambda m: _num(m["base_position_error_max_380_400"], 2),
        ),
        (
            "base position error max over the reachable segments [m]",
            lambda m: f"{m['base_position_error_max_reachable']:.3f}",
        ),
        (
            "min barrier: obstacle distance - (r + 0.02) [m]",
            lambda m: f"{m['min_barrier'].get('obstacle1', float('nan')):+.4f}",
        ),
        (
            "min barrier: actuation index - 0.1",
            lambda m: f"{m['min_barrier'].get('actuation_index', float('nan')):+.4f}",
        ),
        (
            "min barrier: joint limits [rad]",
            lambda m: f"{m['min_barrier'].get('joint_limits', float('nan')):+.4f}",
        ),
        (f"fallback steps (rung > 0) of {metrics[keys[0]]['n_steps']}", fb),
        (
            "steps with the rate bound active [%]",
            lambda m: f"{100 * m['rate_bound_active_fraction']:.1f}",
        ),
        (
            "max thrust [N] / max joint torque [N m]",
            lambda m: f"{m['max_abs_thrust']:.2f} / {m['max_abs_torque']:.2f}",
        ),
        ("max internal force (null space of B) [N]", lambda m: f"{m['internal_force_max']:.2f}"),
        (
            "QP time per step, median / p95 [ms]",
            lambda m: f"{m['solve_time_ms']['median']:.2f} / {m['solve_time_ms']['p95']:.2f}",
        ),
        (
            "wall time of the 400-s run [s] (real-time factor)",
            lambda m: f"{m['wall_time_s']:.1f} ({m['realtime_factor']:.0f}x)",
        ),
        (
            "set-up and warm-up step before the loop (numba compile or cache load) [s]",
            lambda m: f"{m['compile_time_s']:.1f}",
        ),
        ("headline claims held (see below)", _claims),
    ]
    head = "| metric | " + " | ".join(dict(CONTROLLERS)[k] for k in keys) + " |"
    lines = [head, "|---|" + "---:|" * len(keys)]
    for label, fn in rows:
        lines.append(f"| {label} | " + " | ".join(fn(metrics[k]) for k in keys) + " |")
    return "\n".join(lines)


def ensemble_table(ens: dict) -> str:
    """Worst case and spread over the ensemble, per controller."""
    names = [k for k, _ in CONTROLLERS if k in ens]
    n = ens[names[0]]["n_runs"]
    rows = [
        (
            "worst reachable tracking error at segment end [mm]",
            "worst_reachable_tracking_error",
            1e3,
            2,
        ),
        (
            "worst reachable attitude tracking error",
            "worst_reachable_attitude_tracking_error",
            1.0,
            4,
        ),
        ("EE tracking error max, 380-400 s [mm]", "ee_position_error_max_380_400", 1e3, 2),
        ("base position error max, 380-400 s [m]", "base_position_error_max_380_400", 1.0, 2),
        (
            "base position error max over the reachable segments [m]",
            "base_position_error_max_reachable",
            1.0,
            3,
        ),
        ("min barrier", "min_barrier", 1.0, 4),
        ("fallback steps", "fallback_steps", 1.0, 0),
        ("max thrust [N]", "max_abs_thrust", 1.0, 2),
        ("max internal force [N]", "internal_force_max", 1.0, 2),
    ]
    head = (
        "| over the ensemble (min - max) | "
        + " | ".join(dict(CONTROLLERS)[k] for k in names)
        + " |"
    )
    lines = [head, "|---|" + "---:|" * len(names)]
    for label, key, scale, digits in rows:
        cells = []
        for k in names:
            lo, hi = ens[k]["spread"][key]
            cells.append(f"{scale * lo:.{digits}f} - {scale * hi:.{digits}f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    held = []
    for k in names:
        claims = ens[k]["claims_held_in_every_run"]
        bad = [c for c, ok in claims.items() if not ok]
        held.append("all" if not bad else "not: " + ", ".join(bad))
    lines.append("| claims held in every run | " + " | ".join(held) + " |")
    return (
        f"{n} runs per controller (the packaged start and {n - 1} perturbed ones).\n\n"
        + "\n".join(lines)
    )


def replace_block(text: str, name: str, body: str) -> str:
    """Return ``text`` with the block between the ``name`` markers replaced by ``body``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if start not in text or end not in text:
        raise SystemExit(f"README has no {start} ... {end} block")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{body}\n{end}{tail}"


def main(argv: list[str] | None = None) -> int:
    """Rewrite the README blocks and copy the figures; see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="output folder of python -m aiauv_gym.scenario")
    p.add_argument("--readme", type=Path, default=ROOT / "README.md")
    p.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures")
    p.add_argument("--check", action="store_true", help="only check that README is up to date")
    args = p.parse_args(argv)
    metrics = json.loads((args.run / "metrics.json").read_text())
    body = segment_table(metrics) + "\n\n" + summary_table(metrics)
    text = args.readme.read_text()
    new = replace_block(text, "scenario-table", body)
    ens_path = args.run / "ensemble.json"
    if ens_path.exists():
        new = replace_block(
            new, "scenario-ensemble", ensemble_table(json.loads(ens_path.read_text()))
        )
    if args.check:
        ok = new == text
        print("README tables are up to date" if ok else "README tables differ from the run")
        return 0 if ok else 1
    args.readme.write_text(new)
    args.figures.mkdir(parents=True, exist_ok=True)
    for name in FIGURES:
        if (args.run / name).exists():
            shutil.copyfile(args.run / name, args.figures / name)
    shutil.copyfile(args.run / "metrics.json", args.figures / "metrics_scenario.json")
    if ens_path.exists():
        shutil.copyfile(ens_path, args.figures / "ensemble_scenario.json")
    print(f"README tables rewritten from {args.run}; figures copied to {args.figures}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
