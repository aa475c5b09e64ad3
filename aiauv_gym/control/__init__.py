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
from aiauv_gym.control.disturbance import (
    DisturbanceEstimate,
    DisturbanceObserver,
    disturbed_context,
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
from aiauv_gym.control.input_box import InputBox
from aiauv_gym.control.plant import PlantSpec
from aiauv_gym.control.reference import PoseReference, ThirdOrderReference
from aiauv_gym.control.safe_set import MARGIN_KINDS, SafeSet

__all__ = [
    "MARGIN_KINDS",
    "RECOMMENDED",
    "BarrierRow",
    "CLFECBFController",
    "CLFRow",
    "ControlStep",
    "DecoupledController",
    "DecoupledResult",
    "DisturbanceEstimate",
    "DisturbanceObserver",
    "HardBarrierLevel",
    "HierarchicalQP",
    "HierarchyResult",
    "InputBox",
    "Level",
    "Objective",
    "PlantSpec",
    "PoseReference",
    "SafeSet",
    "ThesisGains",
    "ThesisTasks",
    "ThirdOrderReference",
    "decoupled_controller",
    "disturbed_context",
    "hierarchical_controller",
    "n_task_controller",
    "thesis_tasks",
]
