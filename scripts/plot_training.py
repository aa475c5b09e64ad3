"""Training curves and violation counts of ``train.py`` runs, for ``docs/results.md``.

    python scripts/plot_training.py runs/ppo_filter_s0 runs/ppo_nofilter_s0 \
        --out docs/figures/training_curves.png

Reads each run's ``episodes.csv`` (one row per training episode: timestep, return,
cost = steps with a barrier violation, interventions of the filter, length) and
prints a markdown table: episodes, environment steps, violating steps and episodes
with a violation during training, mean return of the last 10 % of episodes, mean
episode length.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def load(run: Path) -> dict[str, np.ndarray]:
    """Columns of ``run/episodes.csv`` as float arrays."""
    with open(run / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _smooth(t: np.ndarray, y: np.ndarray, bins: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Mean of y in equal bins of t (episode returns are noisy and unevenly spaced)."""
    edges = np.linspace(t.min(), t.max(), bins + 1)
    idx = np.clip(np.digitize(t, edges) - 1, 0, bins - 1)
    keep = [i for i in range(bins) if np.any(idx == i)]
    return (
        np.array([t[idx == i].mean() for i in keep]),
        np.array([y[idx == i].mean() for i in keep]),
    )


def main() -> None:
    """Plot and print the summary."""
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=Path("docs/figures/training_curves.png"))
    args = ap.parse_args()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    print(
        "| run | episodes | env steps | violating steps | episodes with a violation "
        "| mean return, last 10 % of episodes | mean episode length |"
    )
    print("|---|---|---|---|---|---|---|")
    for run in args.runs:
        d = load(run)
        n = len(d["return"])
        tail = slice(int(0.9 * n), n)
        print(
            f"| {run.name} | {n} | {int(d['timestep'][-1])} | {int(d['cost'].sum())} | "
            f"{int((d['cost'] > 0).sum())} | {d['return'][tail].mean():.1f} | "
            f"{d['length'].mean():.1f} |"
        )
        per_step = d["return"] / np.maximum(d["length"], 1)
        steps_k = d["timestep"] / 1e3
        axes[0].plot(*_smooth(steps_k, per_step), label=run.name)
        axes[1].plot(steps_k, np.cumsum(d["cost"]), label=run.name)
        axes[2].plot(*_smooth(steps_k, d["length"]), label=run.name)
    axes[0].set_ylabel("return per step (binned mean)")
    axes[1].set_ylabel("cumulative violating steps")
    axes[2].set_ylabel("episode length [steps] (binned mean)")
    for ax in axes:
        ax.set_xlabel("environment steps [thousands]")
        ax.legend()
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
