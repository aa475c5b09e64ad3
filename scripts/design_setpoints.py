"""Find witness joint angles for the scenario's end-effector set-points.

Each reachable set-point of ``aiauv_gym/configs/thesis_scenario.json`` is defined by
a joint configuration (a *witness*) with the base held at its start pose: the
set-point is the end-effector pose there, so it is reachable with the base held by
construction. This script finds witnesses whose end-effector lies near a list of
goal positions, within +-45 deg and with an actuation index >= 0.16 (safely above
sigma_b,min = 0.1), by bounded least squares on the forward kinematics. It prints
JSON to paste into the config.

    python scripts/design_setpoints.py
"""

from __future__ import annotations

import json

import numpy as np
from scipy.optimize import least_squares

from aiauv_gym.model import AIAUV
from aiauv_gym.model.actuation import actuation_index

BASE = np.array([1.43, 2.2, -10.0, 1.0, 0.0, 0.0, 0.0])
GOALS = [
    (3.2, 4.0, -9.7),
    (3.5, 3.2, -10.3),
    (3.5, 2.4, -9.8),
    (3.2, 1.6, -10.2),
    (3.0, 1.0, -9.9),
    (3.4, 1.4, -10.1),
]


def witness(model: AIAUV, goal: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Joint angles whose end-effector is at ``goal``, near ``start``, sigma_b >= 0.16."""
    lim = np.deg2rad(45.0)

    def residual(theta: np.ndarray) -> np.ndarray:
        pe = model.end_effector_pose(np.concatenate([BASE, theta]))[:3, 3]
        sigma = actuation_index(model, theta).value
        return np.concatenate([pe - goal, 0.05 * (theta - start), [10.0 * min(0.0, sigma - 0.16)]])

    sol = least_squares(residual, start, bounds=(-lim, lim))
    return sol.x


def main() -> None:
    """Print the witnesses as JSON."""
    model = AIAUV()
    theta = np.array([np.pi / 6, 0.0] * 4)
    out = []
    for goal in GOALS:
        theta = witness(model, np.array(goal), theta)
        pe = model.end_effector_pose(np.concatenate([BASE, theta]))[:3, 3]
        sigma = actuation_index(model, theta).value
        out.append(
            {
                "witness_theta": np.round(theta, 4).tolist(),
                "_ee": np.round(pe, 3).tolist(),
                "_sigma_b": round(sigma, 3),
            }
        )
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
