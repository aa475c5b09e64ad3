"""How fast and how well the online disturbance estimate converges, per condition.

The reference controller (``disturbance="observer"``) holds Reach seed 0 for 200
steps (20 s) in each condition; reported: the time after which the current error
stays within 0.02 m/s, the largest error after 5 s, the smallest ``current_bound``
after 5 s and whether the bound covered the error at every sample after the first.

    python benchmarks/disturbance_convergence.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.envs.ocean import DEFAULT_SENSOR_NOISE
from aiauv_gym.model import VehicleParams
from aiauv_gym.model.current import GaussMarkovCurrent
from baselines import ReferencePolicy

NOMINAL = VehicleParams.eelume()
CONDITIONS = {
    "constant 0.3 m/s along x": {"current": (0.3, 0.0, 0.0)},
    "constant 0.3 m/s along y": {"current": (0.0, 0.3, 0.0)},
    "Gauss-Markov, mean 0.25 m/s (package defaults)": {
        "current": GaussMarkovCurrent(mean_speed=0.25)
    },
    "Gauss-Markov, mean 0.25 m/s, 20 s correlation time": {
        "current": GaussMarkovCurrent(
            mean_speed=0.25,
            speed_time_constant=20.0,
            direction_std=0.3,
            direction_time_constant=20.0,
        )
    },
    "0.25 m/s + damping x0.85": {
        "current": (0.25, 0.0, 0.0),
        "plant_params": NOMINAL.perturbed(damping=0.85),
    },
    "0.25 m/s + mismatch +15 %": {
        "current": (0.25, 0.0, 0.0),
        "plant_params": NOMINAL.perturbed(
            mass=1.15, added_mass=1.15, damping=0.85, thruster_gains=0.85
        ),
    },
    "0.25 m/s + sensor noise (estimated state)": {
        "current": (0.25, 0.0, 0.0),
        "observation_noise": DEFAULT_SENSOR_NOISE,
        "feedback": "estimated",
    },
}


def run(kwargs: dict, steps: int = 200, seed: int = 0) -> dict:
    """Errors and bounds of the estimate along one held episode."""
    env = gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs", **kwargs)
    policy = ReferencePolicy(env, "hierarchical", disturbance="observer")
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    errors, bounds = [], []
    for _ in range(steps):
        obs, *_ = env.step(policy.predict(obs)[0])
        est = policy.estimate()
        errors.append(float(np.linalg.norm(est.current - base.current_velocity)))
        bounds.append(est.current_bound)
    err, bound = np.array(errors), np.array(bounds)
    above = np.nonzero(err > 0.02)[0]
    k5 = int(round(5.0 / base.dt))
    return {
        "within_0.02_after_s": (above[-1] + 2) * base.dt if len(above) else base.dt,
        "never": bool(len(above) and above[-1] == len(err) - 1),
        "max_error_after_5s": float(err[k5:].max()),
        "min_bound_after_5s": float(bound[k5:].min()),
        "covered": bool(np.all(err[1:] <= bound[1:])),
    }


def main() -> None:
    print(
        "| condition | within 0.02 m/s after [s] | error after 5 s (max) [m/s] "
        "| bound after 5 s (min) [m/s] | bound covers the error |"
    )
    print("|---|---|---|---|---|")
    for name, kwargs in CONDITIONS.items():
        r = run(kwargs)
        t = "not within 20 s" if r["never"] else f"{r['within_0.02_after_s']:.1f}"
        print(
            f"| {name} | {t} | {r['max_error_after_5s']:.4f} | {r['min_bound_after_5s']:.3f} "
            f"| {'always' if r['covered'] else 'not always'} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
