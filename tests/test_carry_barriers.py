"""How a level's barrier rows reach the levels below: at u*'s value (3.64) or their bound."""

from __future__ import annotations

import numpy as np
import pytest

from aiauv_gym.control.hierarchy import (
    BarrierRow,
    CLFRow,
    HierarchicalQP,
    Level,
    LevelShape,
    Objective,
)
from aiauv_gym.errors import ConfigurationError


def _levels() -> list[Level]:
    """Level 1: drive u0 to -1, keep |u1| <= 1 (inactive); level 2: drive u1 to -0.5."""
    level1 = Level(
        [CLFRow(np.array([1.0, 0.0]), -1.0, 1e3, "u0")],
        [
            BarrierRow(np.array([0.0, 1.0]), -1.0, None, "u1_lower"),
            BarrierRow(np.array([0.0, -1.0]), -1.0, None, "u1_upper"),
        ],
    )
    level2 = Level([CLFRow(np.array([0.0, 1.0]), -0.5, 1e3, "u1")], [])
    return [level1, level2]


@pytest.mark.parametrize("carry", ["value", "bound"])
def test_inactive_barrier_pair_pins_level_two_only_when_carried_at_its_value(carry):
    """An inactive pair of opposite rows freezes u1 under "value"; "bound" leaves it free.

    Either way the level-1 rows hold at level 2's answer: the CLF row within the
    carried tolerance, both barrier rows exactly.
    """
    hqp = HierarchicalQP(2, [LevelShape(1, 2), LevelShape(1, 0)], 50.0, carry_barriers=carry)
    objective = Objective(1e-3 * np.eye(2), np.zeros(2))
    res = hqp.solve(_levels(), objective, np.zeros(2))
    assert res.rung == 0
    u1_level1 = res.levels[0].z[1]
    assert abs(u1_level1) < 1e-6  # level 1 leaves u1 at the minimum-norm 0
    assert res.u[0] <= -1.0 + 1e-5
    assert -1.0 - 1e-9 <= res.u[1] <= 1.0 + 1e-9
    if carry == "value":
        assert abs(res.u[1] - u1_level1) < 1e-5  # pinned: level 2 cannot pursue its task
    else:
        assert res.u[1] <= -0.5 + 1e-5  # level 2 reaches its set-point inside the bounds


def test_unknown_carry_mode_raises():
    with pytest.raises(ConfigurationError, match="carry_barriers"):
        HierarchicalQP(2, [LevelShape(1, 2)], 50.0, carry_barriers="slack")
