"""Helpers shared by several test modules (pytest puts tests/ on the path: ``import helpers``)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from aiauv_gym.registration import register_envs
from baselines import ReferencePolicy


class ToyCostEnv(gym.Env):
    """A one-dimensional toy env with a scripted cost, for the cost bookkeeping tests.

    Subclasses set ``cost(k)`` of step ``k`` (1, 2, ... since the reset), and may set
    ``length`` (the episode terminates at step ``length``; None: never, a time limit
    ends it), ``reward`` (every step's), ``reset_info`` and ``extra_info(k)``.
    Observations are always zero.
    """

    observation_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
    length: int | None = None
    reward: float = 1.0
    reset_info: dict[str, Any] = {}

    def cost(self, k: int) -> float:
        """The cost of step ``k``."""
        raise NotImplementedError

    def extra_info(self, k: int) -> dict[str, Any]:
        """Info keys of step ``k`` besides ``"cost"``."""
        return {}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(1, np.float32), dict(self.reset_info)

    def step(self, action):
        self.k += 1
        last = self.k == self.length
        info = {"cost": self.cost(self.k), **self.extra_info(self.k)}
        return np.zeros(1, np.float32), self.reward, last, False, info


def reach_with_reference_policy(kind: str, check_action_bound: bool = False) -> None:
    """Drive a Reach env (target 0.3 m away, seed 1) with ``ReferencePolicy(env, kind)``.

    Asserts at every step that no barrier is violated (``min_barrier >= -1e-6``) and
    the episode does not terminate before success, and that the target is reached
    within 450 steps; with ``check_action_bound`` also that every action is in [-1, 1].
    """
    register_envs()
    env = gym.make("aiauv_gym/AIAUVReach-v1", action_mode="inputs", target_distance=(0.3, 0.3))
    policy = ReferencePolicy(env, kind)
    obs, _ = env.reset(seed=1)
    start, reached = True, False
    for _ in range(450):
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        if check_action_bound:
            assert np.all(np.abs(action) <= 1.0)
        obs, _, term, _, info = env.step(action)
        assert info["min_barrier"] >= -1e-6
        if info["is_success"]:
            reached = True
            break
        assert not term
    assert reached, f"error left {info['ee_position_error']:.3f} m"


def assert_infos_equal(a: dict, b: dict, where: str) -> None:
    """Vector-env infos equal key for key, dtype and value (``final_obs`` entry by entry)."""
    assert set(a) == set(b), f"{where}: keys differ: {set(a) ^ set(b)}"
    for key, ref in b.items():
        got = a[key]
        if isinstance(ref, dict):
            assert_infos_equal(got, ref, f"{where}/{key}")
        elif key == "final_obs":
            for g, r in zip(got, ref, strict=True):
                assert (g is None and r is None) or np.array_equal(g, r), f"{where}/final_obs"
        else:
            assert got.dtype == ref.dtype, f"{where}/{key}: dtype {got.dtype} != {ref.dtype}"
            assert np.array_equal(got, ref), f"{where}/{key}: {got} != {ref}"


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
"""The repository's ``scripts/`` folder (not a package: its files are loaded by path)."""


def load_script(name: str) -> ModuleType:
    """The module of ``scripts/<name>.py``, loaded from its file."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
