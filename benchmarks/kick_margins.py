"""Measure the certificate margins that cover one bounded StationKeeping kick.

For states visited by the filtered env under random and bang-bang actions (kicks off),
and a certified candidate input at each, compare the brake-backup rollout from the
state with the rollouts from the same state kicked by every vertex of the kick box
(+-bound per world axis, 8 vertices) and the 6 axis extremes. The worst drop of each
barrier's minimum along the rollout, per barrier kind, divided by the bound, is the
margin per unit kick; ``AIAUVStationKeepingEnv.MARGIN_PER_KICK`` is 1.5 x that.

    python benchmarks/kick_margins.py --bound 0.01 --seeds 4 --steps 120
"""

from __future__ import annotations

import argparse
import itertools

import gymnasium as gym
import numpy as np

import aiauv_gym  # noqa: F401  (registers the ids)
from aiauv_gym.cli_types import DefaultsHelpFormatter, nonnegative_float, positive_int
from aiauv_gym.model.kinematics import quat_to_rot
from aiauv_gym.wrappers import SafetyFilter

KINDS = ("obstacle", "actuation_index", "joint_limits")


def rollout_minima(env: SafetyFilter, x: np.ndarray, u0: np.ndarray, steps: int) -> np.ndarray:
    """Per-barrier minimum over one period of u0 and ``steps - 1`` periods of the brake."""
    base, cert = env.unwrapped, env.certifier
    n_sub = 4
    h = base.dt / n_sub
    lowest = np.full(len(base.barrier_names), np.inf)
    u = u0.copy()
    for _ in range(steps):
        for _ in range(n_sub):
            x = base.model.step(x, u, h)
            lowest = np.minimum(lowest, cert.barrier_values(x))
        u = cert.brake(x, u)
    return lowest


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=DefaultsHelpFormatter
    )
    parser.add_argument(
        "--bound", type=nonnegative_float, default=0.01, help="kick bound per axis [m/s]"
    )
    parser.add_argument("--seeds", type=positive_int, default=4, help="episodes")
    parser.add_argument("--steps", type=positive_int, default=120, help="filtered steps per seed")
    parser.add_argument("--every", type=positive_int, default=10, help="test every k-th state")
    parser.add_argument("--horizon", type=positive_int, default=40, help="rollout length [periods]")
    args = parser.parse_args()
    env = SafetyFilter(
        gym.make("aiauv_gym/AIAUVStationKeeping-v1", action_mode="inputs", kick_probability=0.0)
    )
    base = env.unwrapped
    kind = np.array(
        [
            next(i for i, k in enumerate(("obst", "actu", "join")) if n.startswith(k))
            for n in base.barrier_names
        ]
    )
    b = args.bound
    kicks = [np.array(v) for v in itertools.product((-b, b), repeat=3)]
    kicks += [s * b * np.eye(3)[i] for i in range(3) for s in (-1.0, 1.0)]
    rng = np.random.default_rng(0)
    worst = np.zeros(3)
    tested = 0
    for seed in range(args.seeds):
        env.reset(seed=seed)
        for k in range(args.steps):
            a = rng.uniform(-1, 1, 15) if k % 2 else np.sign(rng.uniform(-1, 1, 15))
            *_, term, trunc, _ = env.step(a)
            if term or trunc:
                break
            if k % args.every:
                continue
            x = base.state
            _, u_rl = base.scale_action(rng.uniform(-1, 1, 15))
            u = env.filter_input(u_rl)["applied_input"]
            ref = rollout_minima(env, x, u, args.horizon)
            rot = quat_to_rot(x[3:7] / np.linalg.norm(x[3:7]))
            for kick in kicks:
                xk = x.copy()
                xk[15:18] += rot.T @ kick
                drop = ref - rollout_minima(env, xk, u, args.horizon)
                for j in range(3):
                    worst[j] = max(worst[j], float(drop[kind == j].max()))
            tested += 1
        drops = dict(zip(KINDS, worst.round(4), strict=True))
        print(f"seed {seed}: states {tested}, worst drop per kind {drops}")
    per_unit = worst / b
    print("worst drop per unit kick [per m/s]:", dict(zip(KINDS, per_unit.round(3), strict=False)))
    print(
        "1.5 x (MARGIN_PER_KICK candidates):",
        dict(zip(KINDS, (1.5 * per_unit).round(2), strict=False)),
    )


if __name__ == "__main__":
    main()
