"""Physics of the articulated intervention AUV: parameters, kinematics, dynamics, integration.

The model never imports the controller or the environments.
"""

from aiauv_gym.model.current import ConstantCurrent, CurrentModel, GaussMarkovCurrent
from aiauv_gym.model.params import VehicleParams
from aiauv_gym.model.vehicle import AIAUV, DynamicsTerms, StateView

__all__ = [
    "AIAUV",
    "ConstantCurrent",
    "CurrentModel",
    "DynamicsTerms",
    "GaussMarkovCurrent",
    "StateView",
    "VehicleParams",
]
