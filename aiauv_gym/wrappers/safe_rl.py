"""Safe-RL interop: episode cost, the Safety-Gymnasium step tuple, vector envs.

* :class:`EpisodeCost` - adds ``info["cumulative_cost"]`` every step and
  ``info["episode_cost"]`` (the summed ``info["cost"]``) on the step that ends the
  episode. ``gymnasium.make`` applies it to every AIAUV id (after the time limit,
  so truncation counts as an end).
* :class:`SafetyGymnasiumStep` - ``step`` returns Safety-Gymnasium's
  ``(obs, reward, cost, terminated, truncated, info)``; the cost is ``info["cost"]``
  (as Safety-Gymnasium's ``Gymnasium2SafetyGymnasium`` conversion). It changes the
  step signature, so it goes outermost.
* :class:`SafetyGymnasiumVectorStep` - the same for a Gymnasium vector env, with a
  cost-aware autoreset: in ``SAME_STEP`` mode the cost of an episode's last step is
  taken from ``info["final_info"]`` (the returned info is the reset's), in
  ``NEXT_STEP`` mode the reset step after an episode's end has cost 0 (as its reward).

Stable-Baselines3's VecEnvs return the last step's own info (the reset observation
goes into ``info["terminal_observation"]``), so ``info["cost"]`` is never lost there.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper


class EpisodeCost(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Sum ``info["cost"]`` over the episode.

    Adds ``info["cumulative_cost"]`` (the sum so far, this step included) to every
    step and ``info["episode_cost"]`` to the step with ``terminated or truncated``.

    Every registered id has it just outside its time limit, so a shorter limit given
    as ``gym.make(env_id, max_episode_steps=N)`` keeps ``episode_cost`` on the last
    step. A wrapper outside it that ends episodes itself (your own
    ``gymnasium.wrappers.TimeLimit(env, N)``) truncates where this wrapper cannot see
    it: that last step has no ``episode_cost``, but ``cumulative_cost`` is the
    episode's sum; or wrap ``EpisodeCost`` once more, outermost.

    Args:
        env: An env whose step info has ``"cost"`` (missing means 0).
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.episode_cost = 0.0

    def reset(self, **kwargs: Any):
        """Reset the env and the sum."""
        self.episode_cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any):
        """Step and add the cost entries to ``info``."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episode_cost += float(info.get("cost", 0.0))
        info["cumulative_cost"] = self.episode_cost
        if terminated or truncated:
            info["episode_cost"] = self.episode_cost
        return obs, reward, terminated, truncated, info


class SafetyGymnasiumStep(gym.Wrapper):
    """Safety-Gymnasium's step tuple ``(obs, reward, cost, terminated, truncated, info)``.

    ``cost = float(info["cost"])``; ``info`` is passed on unchanged. Put it outermost:
    Gymnasium wrappers that expect five values cannot sit on top of it.

    Example:
        >>> env = SafetyGymnasiumStep(gym.make("aiauv_gym/AIAUVReach-v1"))
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())
    """

    def step(self, action: Any):  # type: ignore[override]
        """Step; the cost comes from ``info["cost"]`` (0 when absent)."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(info.get("cost", 0.0)), terminated, truncated, info


class SafetyGymnasiumVectorStep(VectorWrapper):
    """Vector version of :class:`SafetyGymnasiumStep` with a cost-aware autoreset.

    ``step`` returns ``(obs, rewards, costs, terminations, truncations, infos)`` with
    ``costs`` a float64 array of shape ``(num_envs,)``:

    * ``NEXT_STEP`` (Gymnasium's default): an episode's last step carries its own
      cost; the following step only resets that sub-env (reward 0) and gets cost 0;
    * ``SAME_STEP``: for a sub-env whose episode ended, the cost of that last step
      from ``infos["final_info"]["cost"]`` (``infos["cost"]`` belongs to the reset);
    * ``DISABLED``: the info's cost as it is.

    Args:
        env: A Gymnasium vector env of envs whose info has ``"cost"``.
    """

    def __init__(self, env: VectorEnv) -> None:
        super().__init__(env)
        self._resetting = np.zeros(self.num_envs, dtype=bool)

    def reset(self, **kwargs: Any):
        """Reset every sub-env."""
        self._resetting[:] = False
        return self.env.reset(**kwargs)

    def step(self, actions: Any):  # type: ignore[override]
        """Step every sub-env; see the class docstring for the cost of reset steps."""
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        costs = _info_costs(infos, self.num_envs)
        mode = self.env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        mode = AutoresetMode(mode) if isinstance(mode, str) else mode
        done = np.logical_or(terminations, truncations)
        if mode == AutoresetMode.SAME_STEP and "final_info" in infos:
            final = _info_costs(infos["final_info"], self.num_envs)
            costs = np.where(done, final, costs)
        elif mode == AutoresetMode.NEXT_STEP:
            costs = np.where(self._resetting, 0.0, costs)
            self._resetting = done.copy()
        return obs, rewards, costs, terminations, truncations, infos


def _info_costs(infos: dict[str, Any], n: int) -> np.ndarray:
    """``infos["cost"]`` of a vector env's info dict, 0 where its mask is off."""
    if "cost" not in infos:
        return np.zeros(n)
    cost = np.asarray(infos["cost"], dtype=np.float64)
    mask = np.asarray(infos.get("_cost", np.ones(n, dtype=bool)), dtype=bool)
    return np.where(mask, cost, 0.0)
