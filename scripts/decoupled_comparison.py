"""Decoupled baseline against the unified controllers, with and without saturation.

    python scripts/decoupled_comparison.py --jobs 2

runs the thesis scenario (400 s) with the unified controllers (``hierarchical``,
``n_task``) and the decoupled baseline (its default singularity-robust projection and
the exact one) on the packaged config and on variants with tighter input limits and
rate bounds, writes every run's metrics to
``docs/figures/decoupled_comparison.json`` and rewrites the table between
``<!-- decoupled:start -->`` and ``<!-- decoupled:end -->`` in ``docs/controller.md``.
Where ``README.md`` has ``<!-- decoupled-table:start -->`` ...
``<!-- decoupled-table:end -->``, the short table of three variants goes there too.
``--check`` only reports whether the tables are the ones the JSON gives (exit status
1 if not); ``--from-json`` regenerates them from the JSON without running.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "controller.md"
DATA = ROOT / "docs" / "figures" / "decoupled_comparison.json"
README = ROOT / "README.md"
START, END = "<!-- decoupled:start -->", "<!-- decoupled:end -->"
#: The README's short table (written only where README.md has these markers).
README_START, README_END = "<!-- decoupled-table:start -->", "<!-- decoupled-table:end -->"
README_VARIANTS = ("thesis scenario (u_max 50, du_max 0.1)",)
#: (label, controller, config overrides of the controller): the table's controllers.
CONTROLLERS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("hierarchical", "hierarchical", {}),
    ("n_task", "n_task", {}),
    ("decoupled (SR)", "decoupled", {}),
    ("decoupled (exact projection)", "decoupled", {"decoupled": {"projection": "exact"}}),
)

#: (label, config overrides): the packaged scenario and its input-limit variants.
VARIANTS: tuple[tuple[str, dict[str, float]], ...] = (
    ("thesis scenario (u_max 50, du_max 0.1)", {}),
    ("u_max 10", {"u_max": 10.0}),
    ("u_max 1", {"u_max": 1.0}),
    ("du_max 0.05 (rate bound 2x tighter)", {"du_max": 0.05}),
    ("du_max 1.0 (rate bound 10x looser)", {"du_max": 1.0}),
)


def _run(args: tuple[str, dict[str, Any], str, str, float | None]) -> dict[str, Any]:
    from aiauv_gym.scenario.config import ScenarioConfig
    from aiauv_gym.scenario.metrics import compute_metrics
    from aiauv_gym.scenario.runner import run_scenario

    label, overrides, name, controller, duration = args
    extra = {} if duration is None else {"duration": duration}
    cfg = ScenarioConfig.load(None, **overrides, **extra)
    m = compute_metrics(run_scenario(cfg, controller, progress=False), cfg)
    return {"variant": label, "overrides": overrides, "controller": name, "metrics": m}


def _mm(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{1e3 * v:.{digits}f}"


def row(r: dict[str, Any]) -> str:
    """One table row of a run."""
    m = r["metrics"]
    reach = m["segment_reachable"]
    ends = [e for e, ok in zip(m["ee_tracking_error_end_of_segment"], reach, strict=True) if ok]
    done = [e for e in ends if e is not None]
    tracked = sum(e < 0.01 for e in done)
    alloc = m.get("allocation_error")
    alloc_cell = "-" if alloc is None else f"{alloc['median']:.2g} / {alloc['max']:.3g}"
    return (
        f"| {r['variant']} | {r['controller']} | {_mm(max(done) if done else None, 1)} | "
        f"{tracked}/{len(done)} | {_mm(m['ee_tracking_error_max_380_400'])} | "
        f"{min(m['min_barrier'].values()):+.4f} | {alloc_cell} | "
        f"{100 * m['input_box_active_fraction']:.1f} | {m['max_abs_thrust']:.2f} | "
        f"{m['base_position_error_max_reachable']:.3f} |"
    )


def table(runs: list[dict[str, Any]]) -> str:
    """The markdown table of all runs (variant by variant, controllers in order)."""
    head = (
        "| variant | controller | worst tracking error at reachable segment ends [mm] | "
        "tracked < 1 cm | max EE tracking error 380-400 s [mm] | min barrier | "
        "allocation error median / max [N, N m] | steps with an input on its box [%] | "
        "max thrust [N] | max base error, reachable segments [m] |"
    )
    rule = "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"
    return "\n".join([head, rule, *(row(r) for r in runs)])


def readme_table(runs: list[dict[str, Any]]) -> str:
    """The README's short table: strict priority, barriers and saturation, the thesis variant."""
    lines = [
        "| variant | controller | max EE tracking error 380-400 s [mm] | min barrier | "
        "reachable segments tracked | steps with an input on its box [%] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in runs:
        if r["variant"] not in README_VARIANTS:
            continue
        m = r["metrics"]
        reach = m["segment_reachable"]
        ends = m["ee_tracking_error_end_of_segment"]
        done = [e for e, ok in zip(ends, reach, strict=True) if ok and e is not None]
        lines.append(
            f"| {r['variant']} | {r['controller']} | "
            f"{_mm(m['ee_tracking_error_max_380_400'])} | "
            f"{min(m['min_barrier'].values()):+.4f} | {sum(e < 0.01 for e in done)}/{len(done)} | "
            f"{100 * m['input_box_active_fraction']:.1f} |"
        )
    return "\n".join(lines)


def _block(runs: list[dict[str, Any]], command: str) -> str:
    return f"{START}\n`{command}`; packaged start, one run per cell\n\n{table(runs)}\n{END}"


def _replace(text: str, block: str, start: str = START, end: str = END) -> str:
    if start not in text or end not in text:
        raise SystemExit(f"no {start} ... {end} block to replace")
    head, rest = text.split(start, 1)
    return head + block + rest.split(end, 1)[1]


def _readme(runs: list[dict[str, Any]], readme: Path) -> tuple[str, str] | None:
    """``(old, new)`` README text, or None where it has no decoupled-table markers."""
    if not readme.exists():
        return None
    text = readme.read_text()
    if README_START not in text:
        return None
    block = f"{README_START}\n{readme_table(runs)}\n{README_END}"
    return text, _replace(text, block, README_START, README_END)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison (or read its JSON) and write the table; the exit status."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument("--duration", type=float, default=None, help="simulated time [s] (test)")
    p.add_argument("--from-json", action="store_true", help="only regenerate the table")
    p.add_argument("--check", action="store_true", help="exit 1 if the doc is not up to date")
    p.add_argument("--json", type=Path, default=DATA, help="where the runs' metrics go")
    p.add_argument("--doc", type=Path, default=DOC, help="the markdown file to update")
    p.add_argument("--readme", type=Path, default=README, help="README with the short table")
    args = p.parse_args(argv)
    command = "python scripts/decoupled_comparison.py --jobs 2"
    if args.check or args.from_json:
        runs = json.loads(args.json.read_text())["runs"]
    else:
        tasks = [
            (lab, {**ov, **cov}, name, ctrl, args.duration)
            for lab, ov in VARIANTS
            for name, ctrl, cov in CONTROLLERS
        ]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            runs = list(pool.map(_run, tasks))
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"command": command, "runs": runs}, indent=1))
    text = args.doc.read_text()
    new = _replace(text, _block(runs, command))
    readme = _readme(runs, args.readme)
    if args.check:
        stale = [str(args.doc)] if new != text else []
        if readme is not None and readme[0] != readme[1]:
            stale.append(str(args.readme))
        if stale:
            print(f"{', '.join(stale)} not up to date with {args.json}", file=sys.stderr)
            return 1
        return 0
    args.doc.write_text(new)
    if readme is not None:
        args.readme.write_text(readme[1])
    print(table(runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
