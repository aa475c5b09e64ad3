"""Baseline policies with stable-baselines3's ``predict`` interface.

* :class:`ReferencePolicy`: the CLF-ECBF QP controller of :mod:`aiauv_gym.control`
  (hierarchical, Algorithm 1, or the N-task QP) driving the end-effector to the
  env's target. It reads the state, target, obstacle and previous input from the env
  it was given (a single env or a ``DummyVecEnv``, whose i-th env serves the i-th
  observation of a batch), and
  ``stable_baselines3.common.evaluation.evaluate_policy`` scores it like an agent.
  The actions it returns are inputs / 50 (``action_mode="inputs"``).
* :class:`RandomPolicy` and :class:`ZeroPolicy`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from aiauv_gym.control.controller import (
    hierarchical_controller,
    n_task_controller,
    thesis_tasks,
)
from aiauv_gym.errors import ConfigurationError
from aiauv_gym.model import AIAUV

KINDS = ("hierarchical", "n_task")


class _Layout:
    """Slices of the observation blocks (from ``observation_structure``)."""

    def __init__(self, structure: dict[str, int]):
        self.slices, start = {}, 0
        for name, size in structure.items():
            self.slices[name] = slice(start, start + size)
            start += size

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]


class ReferencePolicy:
    """The thesis's CLF-ECBF QP controller as an SB3-style policy.

    Args:
        env: An AIAUV env or VecEnv (only read at construction, for its constants).
        kind: ``"hierarchical"`` (two levels, (5.81)-(5.82)) or ``"n_task"`` (5.80).
        hold_base: Regulate the base to where it was at the episode start (the
            lower-priority base-position task); otherwise the task follows the base.
    """

    def __init__(self, env: Any, kind: str = "hierarchical", hold_base: bool = True):
        if kind not in KINDS:
            raise ConfigurationError(f"kind must be one of {KINDS}, got {kind!r}")
        base = _unwrapped(env)
        self.kind = kind
        self.hold_base = hold_base
        self.model = AIAUV(max_substep=base.model.max_substep)
        self.input_limit = float(base.input_limit)
        self.du_max = float(base.du_max)
        self.margin = float(base.obstacle_margin)
        self.sigma_min = float(base.sigma_min)
        self.layout = _Layout(base.observation_structure)
        self._envs = [e.unwrapped for e in env.envs] if hasattr(env, "envs") else [base]
        self.n_state = self.model.n_state
        self._slots: list[dict[str, Any] | None] = []
        self.last_steps: list[Any] = []

    # ------------------------------------------------------------ decode
    def _decode(self, obs: np.ndarray, index: int = 0) -> dict[str, Any]:
        """State, target, obstacle and previous input of the ``index``-th env."""
        if index >= len(self._envs):
            raise ConfigurationError(
                f"ReferencePolicy holds {len(self._envs)} envs, not {index + 1}"
            )
        base = self._envs[index]
        return {
            "x": base.state,
            "target_position": base.target.position,
            "target_quaternion": base.target.quaternion,
            "obstacle": base.obstacles[0],
            "u_prev": base.last_input,
        }

    def _controller(self, obstacle: tuple[np.ndarray, float]):
        tasks = thesis_tasks(self.model, obstacles=[obstacle])
        build = hierarchical_controller if self.kind == "hierarchical" else n_task_controller
        return tasks, build(self.model, tasks, du_max=self.du_max)

    def _slot(self, i: int, data: dict[str, Any], start: bool) -> dict[str, Any]:
        while len(self._slots) <= i:
            self._slots.append(None)
        slot = self._slots[i]
        centre, radius = data["obstacle"]
        if start or slot is None or np.linalg.norm(slot["centre"] - centre) > 1e-3:
            tasks, ctrl = self._controller(data["obstacle"])
            slot = {"tasks": tasks, "ctrl": ctrl, "centre": centre, "base": data["x"][:3].copy()}
            self._slots[i] = slot
        return slot

    def act(self, obs: np.ndarray, index: int = 0, episode_start: bool = False) -> np.ndarray:
        """Input (scaled to an action in [-1, 1]) for one observation."""
        data = self._decode(obs, index)
        slot = self._slot(index, data, episode_start)
        tasks, ctrl = slot["tasks"], slot["ctrl"]
        tasks.ee_position.set_reference(data["target_position"])
        tasks.ee_attitude.set_reference(data["target_quaternion"])
        tasks.base_position.set_reference(slot["base"] if self.hold_base else data["x"][:3])
        ctrl.u_prev = np.clip(data["u_prev"], -self.input_limit, self.input_limit)
        step = ctrl.compute(data["x"])
        self.last_steps[index : index + 1] = [step]
        return (step.u / self.input_limit).astype(np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """SB3's predict: actions for one observation (shape (70,)) or a batch (n, 70)."""
        obs = np.asarray(observation)
        if obs.ndim == 1:
            start = bool(np.any(episode_start)) if episode_start is not None else False
            return self.act(obs, 0, start), state
        starts = np.zeros(len(obs), bool) if episode_start is None else np.asarray(episode_start)
        while len(self.last_steps) < len(obs):
            self.last_steps.append(None)
        actions = [self.act(o, i, bool(starts[i])) for i, o in enumerate(obs)]
        return np.stack(actions), state


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]^15`` from a seeded generator."""

    def __init__(self, n_inputs: int = 15, seed: int | None = 0):
        self.n_inputs = n_inputs
        self.rng = np.random.default_rng(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """Random action(s) shaped like the observation batch."""
        obs = np.asarray(observation)
        shape = (self.n_inputs,) if obs.ndim == 1 else (len(obs), self.n_inputs)
        return self.rng.uniform(-1.0, 1.0, shape).astype(np.float32), state


class ZeroPolicy:
    """Zero input (all thrusters and joints off)."""

    def __init__(self, n_inputs: int = 15):
        self.n_inputs = n_inputs

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """Zero action(s) shaped like the observation batch."""
        obs = np.asarray(observation)
        shape = (self.n_inputs,) if obs.ndim == 1 else (len(obs), self.n_inputs)
        return np.zeros(shape, np.float32), state


def _unwrapped(env: Any) -> Any:
    """The base AIAUV env of an env, a wrapper or a VecEnv (its first env)."""
    if hasattr(env, "unwrapped") and hasattr(env.unwrapped, "observation_structure"):
        return env.unwrapped
    if hasattr(env, "envs"):
        return env.envs[0].unwrapped
    raise ConfigurationError(f"cannot find an AIAUV env in {env!r}")
