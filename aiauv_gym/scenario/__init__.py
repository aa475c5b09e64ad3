"""The thesis scenario (Section 5.5), runnable: ``python -m aiauv_gym.scenario``.

Runs the 400-s scenario with the hierarchical and the N-task CLF-ECBF QP
controllers and writes figures, ``metrics.json`` and the raw logs to ``--out``.
"""

from aiauv_gym.scenario.cli import main
from aiauv_gym.scenario.config import ScenarioConfig, SetPoint
from aiauv_gym.scenario.metrics import compute_metrics
from aiauv_gym.scenario.runner import CONTROLLERS, ScenarioLog, run_scenario

__all__ = [
    "CONTROLLERS",
    "ScenarioConfig",
    "ScenarioLog",
    "SetPoint",
    "compute_metrics",
    "main",
    "run_scenario",
]
