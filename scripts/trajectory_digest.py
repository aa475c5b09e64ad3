"""SHA-256 digests of seeded trajectories: is a speed change bit for bit?

Runs, from fixed seeds, 300 steps of the raw Reach env (inputs mode, random inputs),
300 steps of the env + SafetyFilter in each mode (applied inputs and states), 150 of
the robust filter in a current (the same), and
200 steps of the ``task_rates`` env (states and rewards) and 100 steps of the native
vector env (4 vehicles, each batched action mode: states, rewards, observations), and
the episodes the resets draw (every id, 100 seeds each, then 100 unseeded resets: start
state, target, obstacles, observation and the reset info's barriers), and prints one
digest per run. Two checkouts that print the same digests produce the same
trajectories to the last bit on this machine.

Run: ``python scripts/trajectory_digest.py`` (on another checkout:
``PYTHONPATH=<checkout> python scripts/trajectory_digest.py``).
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np

from aiauv_gym.envs.vector import make_vector_env
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()
REACH = "aiauv_gym/AIAUVReach-v1"


def digest(arrays: list) -> str:
    """First 16 hex digits of the SHA-256 of the arrays' float64 bytes."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def main() -> None:
    """Print the digests."""
    rng = np.random.default_rng(0)
    env = gym.make(REACH, action_mode="inputs").unwrapped
    env.reset(seed=1)
    states = []
    for _ in range(300):
        env.step(rng.uniform(-1, 1, 15))
        states.append(env.state)
    print("raw env (inputs, random)", digest(states))
    for mode in ("single", "hierarchical"):
        filt = SafetyFilter(gym.make(REACH, action_mode="inputs"), mode=mode)
        filt.reset(seed=2)
        out = []
        for _ in range(300):
            *_, term, trunc, info = filt.step(rng.uniform(-1, 1, 15).astype(np.float32))
            out += [info["safety"]["applied_input"], filt.unwrapped.state]
            if term or trunc:
                filt.reset()
        print(f"env + SafetyFilter ({mode})", digest(out))
    robust = SafetyFilter(
        gym.make(REACH, action_mode="inputs", current=(0.3, 0.1, 0.0)), robust=True
    )
    robust.reset(seed=3)
    rrng = np.random.default_rng(3)  # its own stream: the digests after it stay comparable
    out = []
    for _ in range(150):
        *_, term, trunc, info = robust.step(rrng.uniform(-1, 1, 15).astype(np.float32))
        out += [info["safety"]["applied_input"], robust.unwrapped.state]
        if term or trunc:
            robust.reset()
    print("env + SafetyFilter (robust, current 0.3 m/s)", digest(out))
    task = gym.make(REACH, action_mode="task_rates")
    task.reset(seed=3)
    out = []
    for _ in range(200):
        _, reward, term, trunc, _ = task.step(rng.uniform(-1, 1, 6).astype(np.float32))
        out += [task.unwrapped.state, [reward]]
        if term or trunc:
            task.reset()
    print("task_rates env (random)", digest(out))
    for action_mode in ("inputs", "input_rates"):
        venv = make_vector_env(REACH, 4, action_mode=action_mode, max_episode_steps=40)
        venv.reset(seed=4)
        vrng = np.random.default_rng(4)
        out = []
        for _ in range(100):
            obs, reward, *_ = venv.step(vrng.uniform(-1, 1, (4, 15)))
            out += [venv.state, reward, obs]
        print(f"native vector env ({action_mode})", digest(out))
    for env_id in (REACH, "aiauv_gym/AIAUVStationKeeping-v1", "aiauv_gym/AIAUVReachAround-v1"):
        print(f"resets ({env_id.split('/')[1]})", digest(reset_draws(env_id)))


def reset_draws(env_id: str, seeds: int = 100) -> list:
    """What each reset drew and what it reports: seeded, then unseeded, resets."""
    env = gym.make(env_id, action_mode="inputs").unwrapped
    out: list = []
    for k in range(2 * seeds):
        obs, info = env.reset(seed=k if k < seeds else None)
        target = env.target
        out += [env.state, target.position, target.quaternion, obs]
        out += [np.append(c, r) for c, r in env.obstacles]
        out.append(list(info["barriers"].values()))
    return out


if __name__ == "__main__":
    main()
