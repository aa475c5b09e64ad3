"""aiauv_gym: articulated intervention AUV simulator, CLF-ECBF QP control and Gymnasium envs."""

from aiauv_gym.errors import AIAUVError
from aiauv_gym.model import AIAUV, VehicleParams
from aiauv_gym.registration import make_vec, register_envs

register_envs()

__version__ = "0.4.0"
__all__ = ["AIAUV", "AIAUVError", "VehicleParams", "__version__", "make_vec"]
