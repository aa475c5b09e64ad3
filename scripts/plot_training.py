"""Training curves and the results table of ``train.py`` runs, for ``docs/results.md``.

    python scripts/plot_training.py runs/ppo_filter_s0 runs/ppo_filter_s1 runs/ppo_nofilter_s0 \
        --out docs/figures/training_curves.png

Runs whose folder names differ only in the ``_s<seed>`` suffix form one configuration:
its curve is the mean over seeds of the binned per-episode values, the band the
spread (min to max over seeds). Panels against environment steps: success rate (at
the episode's last step), return per episode, cost per episode (violating steps) and
the filter's intervention rate. Prints a markdown table per configuration from each
run's ``summary.json``: seeds, evaluation success rate and return (mean +- std over
seeds), the reference controller's return, violating steps during training, steps
and wall time per run (a run without ``summary.json``, still training, gets dashes).
``--upto N`` adds a table of the training episodes up to N env steps per
configuration: episodes, successful ones, the mean return of those in the last
``--window`` steps before N, and violating steps (mean +- std over seeds), so runs of
different lengths are compared at one budget.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

PANELS = (
    ("success", "success rate (training episodes)"),
    ("return", "return per episode"),
    ("cost", "cost per episode [violating steps]"),
    ("intervention_rate", "intervention rate"),
)


def load(run: Path) -> dict[str, np.ndarray]:
    """Columns of ``run/episodes.csv`` as float arrays."""
    with open(run / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def config_name(run: Path) -> str:
    """The folder name without its ``_s<seed>`` suffix."""
    return re.sub(r"_s\d+$", "", run.name)


def binned(t: np.ndarray, y: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of y in each bin of t (NaN where a bin is empty)."""
    idx = np.clip(np.digitize(t, edges) - 1, 0, len(edges) - 2)
    return np.array(
        [y[idx == i].mean() if np.any(idx == i) else np.nan for i in range(len(edges) - 1)]
    )


def _pm(values: list[float], fmt: str = ".2f") -> str:
    if not values:
        return "-"
    return f"{np.mean(values):{fmt}} +- {np.std(values):{fmt}}"


def training_table(groups: dict[str, list[Path]], upto: int, window: int) -> str:
    """Markdown: per configuration, its training episodes ending by env step ``upto``."""
    lines = [
        f"Training episodes ending by env step {upto} (return: those ending in the last "
        f"{window} steps before it; mean +- std over seeds)",
        "",
        "| configuration | seeds | training episodes | successful | return | violating steps |",
        "|---|---|---|---|---|---|",
    ]
    for name, runs in groups.items():
        n, ok, ret, cost = [], [], [], []
        for run in runs:
            d = load(run)
            if d["timestep"].max() < upto:
                raise SystemExit(f"{run} has trained only {d['timestep'].max():.0f} < {upto} steps")
            sel = d["timestep"] <= upto
            recent = sel & (d["timestep"] > upto - window)
            n.append(float(sel.sum()))
            ok.append(float(d["success"][sel].sum()))
            ret.append(float(d["return"][recent].mean()))
            cost.append(float(d["cost"][sel].sum()))
        lines.append(
            f"| {name} | {len(runs)} | {_pm(n, '.0f')} | {_pm(ok, '.1f')} | "
            f"{_pm(ret, '.1f')} | {_pm(cost, '.0f')} |"
        )
    return "\n".join(lines)


def main() -> None:
    """Plot the curves and print the table."""
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/figures/training_curves.png"))
    ap.add_argument("--bins", type=int, default=15)
    ap.add_argument("--upto", type=int, help="also tabulate training episodes up to this step")
    ap.add_argument("--window", type=int, default=100_000, help="--upto: return window [steps]")
    args = ap.parse_args()
    groups: dict[str, list[Path]] = defaultdict(list)
    for run in args.runs:
        groups[config_name(run)].append(run)
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.2))
    print(
        "| configuration | seeds | eval success rate | eval return | reference return "
        "| training violations | env steps per run | wall time per run [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, runs in groups.items():
        data = [load(r) for r in runs]
        t_max = max(d["timestep"].max() for d in data)
        edges = np.linspace(0, t_max, args.bins + 1)
        centres = 0.5 * (edges[1:] + edges[:-1]) / 1e3
        for ax, (key, _) in zip(axes, PANELS, strict=True):
            curves = np.array([binned(d["timestep"], d[key], edges) for d in data])
            ok = np.any(np.isfinite(curves), axis=0)  # bins where some seed ended an episode
            mean = np.nanmean(curves[:, ok], axis=0)
            ax.plot(centres[ok], mean, marker=".", label=f"{name} ({len(runs)} seeds)")
            if len(runs) > 1:
                lo, hi = np.nanmin(curves[:, ok], 0), np.nanmax(curves[:, ok], 0)
                ax.fill_between(centres[ok], lo, hi, alpha=0.2)
        sums = [
            json.loads((r / "summary.json").read_text())
            for r in runs
            if (r / "summary.json").is_file()
        ]
        ref = [s["reference_return"] for s in sums if s.get("reference_return") is not None]
        print(
            f"| {name} | {len(runs)} | {_pm([s['success_rate'] for s in sums])} | "
            f"{_pm([s['mean_return'] for s in sums], '.1f')} | {_pm(ref, '.1f')} | "
            f"{_pm([s['training_violations'] for s in sums], '.0f')} | "
            f"{_pm([s['timesteps'] for s in sums], '.0f')} | "
            f"{_pm([s['wall_time_s'] for s in sums], '.0f')} |"
        )
    if args.upto is not None:
        print()
        print(training_table(groups, args.upto, args.window))
    for ax, (_, label) in zip(axes, PANELS, strict=True):
        ax.set_xlabel("environment steps [thousands]")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)


if __name__ == "__main__":
    main()
