"""CLF-ECBF QP control: tasks, barriers, the QP layer, the hierarchy and controllers.

Also the decoupled baseline (kinematic task priority, velocity loop, allocation) of
:mod:`aiauv_gym.control.decoupled`.

The controller never imports the environments.
"""

from aiauv_gym.control.controller import (
    RECOMMENDED,
    CLFECBFController,
    ControlStep,
    ThesisGains,
    ThesisTasks,
    hierarchical_controller,
    n_task_controller,
    thesis_tasks,
)
from aiauv_gym.control.decoupled import (
    DecoupledController,
    DecoupledResult,
    decoupled_controller,
)
from aiauv_gym.control.hierarchy import (
    BarrierRow,
    CLFRow,
    HardBarrierLevel,
    HierarchicalQP,
    HierarchyResult,
    Level,
    Objective,
)
from aiauv_gym.control.reference import PoseReference, ThirdOrderReference

__all__ = [
    "RECOMMENDED",
    "BarrierRow",
    "CLFECBFController",
    "CLFRow",
    "ControlStep",
    "DecoupledController",
    "DecoupledResult",
    "HardBarrierLevel",
    "HierarchicalQP",
    "HierarchyResult",
    "Level",
    "Objective",
    "PoseReference",
    "ThesisGains",
    "ThesisTasks",
    "ThirdOrderReference",
    "decoupled_controller",
    "hierarchical_controller",
    "n_task_controller",
    "thesis_tasks",
]
