"""Baselines: the QP controllers, a random and a zero policy, with SB3's predict()."""

from baselines.policies import KINDS, RandomPolicy, ReferencePolicy, ZeroPolicy

__all__ = ["KINDS", "RandomPolicy", "ReferencePolicy", "ZeroPolicy"]
