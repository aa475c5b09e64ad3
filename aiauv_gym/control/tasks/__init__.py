"""Equality tasks (RES-CLF outputs): one small class per task, same verbs."""

from aiauv_gym.control.tasks.base import EqualityTask, IOTerms, TaskOutput
from aiauv_gym.control.tasks.base_attitude import BaseAttitudeTask
from aiauv_gym.control.tasks.base_position import BasePositionTask
from aiauv_gym.control.tasks.ee_attitude import EndEffectorAttitudeTask
from aiauv_gym.control.tasks.ee_position import EndEffectorPositionTask
from aiauv_gym.control.tasks.joint_position import JointPostureTask
from aiauv_gym.control.tasks.joint_velocity import JointVelocityTask

__all__ = [
    "BaseAttitudeTask",
    "BasePositionTask",
    "EndEffectorAttitudeTask",
    "EndEffectorPositionTask",
    "EqualityTask",
    "IOTerms",
    "JointPostureTask",
    "JointVelocityTask",
    "TaskOutput",
]
