"""Console-script entries that say which extra is missing instead of a traceback."""

from __future__ import annotations

import sys

TRAIN_DEPENDENCIES = ("stable_baselines3", "torch", "yaml")
"""Modules of the ``train`` extra."""


def train() -> None:
    """``aiauv-train``: :func:`baselines.train.cli`, or exit 1 naming the missing extra."""
    try:
        from baselines.train import cli
    except ModuleNotFoundError as exc:
        if exc.name not in TRAIN_DEPENDENCIES:
            raise
        sys.exit(
            f"aiauv-train: error: {exc.name} is not installed; "
            "install the training extra: pip install 'aiauv_gym[train]'"
        )
    cli()
