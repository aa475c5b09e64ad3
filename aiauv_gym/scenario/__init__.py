"""The thesis scenario (Section 5.5), runnable: ``python -m aiauv_gym.scenario``.

Runs the 400-s scenario with the hierarchical and the N-task CLF-ECBF QP
controllers and writes figures, ``metrics.json`` and the raw logs to ``--out``;
``--ensemble N`` adds N perturbed starts per controller (``ensemble.json``).
"""

from aiauv_gym.scenario.cli import main
from aiauv_gym.scenario.config import PACKAGED, ScenarioConfig, SetPoint
from aiauv_gym.scenario.ensemble import perturbed_configs, run_ensemble, summarize
from aiauv_gym.scenario.metrics import claims, compute_metrics
from aiauv_gym.scenario.runner import CONTROLLERS, ScenarioLog, run_scenario

__all__ = [
    "CONTROLLERS",
    "PACKAGED",
    "ScenarioConfig",
    "ScenarioLog",
    "SetPoint",
    "claims",
    "compute_metrics",
    "main",
    "perturbed_configs",
    "run_ensemble",
    "run_scenario",
    "summarize",
]
