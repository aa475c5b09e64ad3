"""Set-based tasks as exponential CBFs: one small class per barrier, same verbs."""

from aiauv_gym.control.barriers.actuation import ActuationIndexBarrier
from aiauv_gym.control.barriers.base import Barrier, BarrierOutput
from aiauv_gym.control.barriers.joint_limits import JointLimitBarriers
from aiauv_gym.control.barriers.obstacle import SphereObstacleBarrier
from aiauv_gym.control.barriers.rate_aware import RateAwareECBF

__all__ = [
    "ActuationIndexBarrier",
    "Barrier",
    "BarrierOutput",
    "JointLimitBarriers",
    "RateAwareECBF",
    "SphereObstacleBarrier",
]
