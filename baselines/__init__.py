"""Baselines: the QP controllers, a random, a zero and a linear task-mode policy (SB3 API)."""

from baselines.policies import (
    KINDS,
    MISMATCH_OBSERVER,
    UNKNOWN_OCEAN,
    LinearTaskPolicy,
    RandomPolicy,
    ReferencePolicy,
    ZeroPolicy,
)

__all__ = [
    "KINDS",
    "MISMATCH_OBSERVER",
    "UNKNOWN_OCEAN",
    "LinearTaskPolicy",
    "RandomPolicy",
    "ReferencePolicy",
    "ZeroPolicy",
]
