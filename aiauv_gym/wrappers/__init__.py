"""Wrappers of the AIAUV envs: the CBF safety filter."""

from aiauv_gym.wrappers.safety_filter import MODES, SafetyFilter

__all__ = ["MODES", "SafetyFilter"]
