"""Why PPO learns in ``"task_rates"`` and not in ``"task"``: the linear policy under noise.

For each task action mode, the fixed linear policy ``a = clip(-g * error)`` (the
error blocks of :class:`baselines.LinearTaskPolicy`, in units of its default gain:
``g = scale / task_position_step``) plus white Gaussian noise of std ``sigma`` on every
action entry, as a Gaussian policy explores. Prints return and success per
(mode, sigma, scale), mean over ``--seeds`` seeded Reach episodes of 600 steps:

    python scripts/exploration_noise.py --seeds 3

In ``"task"`` the action is re-anchored at the end-effector each step, so the noise's
effect adds up to a random walk; in ``"task_rates"`` it moves a persistent set-point
that the QP tracks, and a small gain already makes progress.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import aiauv_gym  # noqa: F401  (registers the ids)
from baselines import LinearTaskPolicy


def episode(env, policy: LinearTaskPolicy, sigma: float, seed: int) -> tuple[float, bool]:
    """Return and success of one episode of the linear policy plus white noise."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(600):
        mean = policy.predict(obs)[0]
        action = np.clip(mean + sigma * rng.normal(size=6), -1.0, 1.0).astype(np.float32)
        obs, reward, term, trunc, info = env.step(action)
        total += float(reward)
        if term or trunc:
            break
    return total, bool(info["is_success"])


def main() -> None:
    """Print the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--sigmas", type=float, nargs="*", default=[0.0, 0.1, 0.37])
    p.add_argument("--scales", type=float, nargs="*", default=[0.0, 0.05, 0.1, 0.3, 1.0])
    args = p.parse_args()
    print("| mode | noise std | gain / default | mean return | success |")
    print("|---|---|---|---|---|")
    for mode in ("task", "task_rates"):
        env = gym.make("aiauv_gym/AIAUVReach-v1", action_mode=mode)
        default = LinearTaskPolicy(env).gain
        for sigma in args.sigmas:
            for scale in args.scales:
                policy = LinearTaskPolicy(env, gain=scale * default)
                res = [episode(env, policy, sigma, s) for s in range(args.seeds)]
                ret = np.mean([r for r, _ in res])
                ok = np.mean([s for _, s in res])
                print(f"| {mode} | {sigma:g} | {scale:g} | {ret:.0f} | {ok:.2f} |", flush=True)


if __name__ == "__main__":
    main()
