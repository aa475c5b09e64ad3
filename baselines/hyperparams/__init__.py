r"""The RL Zoo hyperparameter files ``<algo>.yml``, shipped with the package.

``rl_zoo3.train --conf-file`` takes a yml path or a module with a ``hyperparams``
dict; the modules :mod:`baselines.hyperparams.ppo` and :mod:`baselines.hyperparams.sac`
are the yml files read as such, so an installed package needs no path::

    python -m rl_zoo3.train --algo ppo --env aiauv_gym/AIAUVReach-v1 \\
        --gym-packages aiauv_gym --conf-file baselines.hyperparams.ppo
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

FOLDER = Path(__file__).resolve().parent
"""The folder of the yml files."""


def load(algo: str) -> dict[str, Any]:
    """The whole table of ``<algo>.yml``: env id -> RL Zoo entry."""
    with open(FOLDER / f"{algo}.yml") as fh:
        return yaml.safe_load(fh)
