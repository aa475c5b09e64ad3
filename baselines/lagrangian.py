r"""PPO-Lagrangian on stable-baselines3: a safe-RL baseline beside the safety filter.

The constrained problem :math:`\max_\pi J_r(\pi)` s.t. :math:`J_c(\pi) \le d`, with
:math:`J_c` the expected cost per episode (the env's ``info["cost"]``, 1 on every step
with a barrier violated, summed over the episode) and :math:`d` the ``cost_limit``, is
solved through its Lagrangian :math:`J_r - \lambda (J_c - d)`: the policy is PPO on
the penalised reward :math:`r - \lambda c`, and the multiplier follows projected dual
ascent after every rollout,

.. math::
    \lambda \leftarrow \mathrm{clip}\big(\lambda + \eta_\lambda (\bar J_c - d),\;
    0,\; \lambda_{\max}\big),

with :math:`\bar J_c` the mean cost of the episodes finished in that rollout
(Ray, Achiam and Amodei 2019, "Benchmarking Safe Exploration in Deep RL", PPO-L; here
with one critic on the penalised reward instead of a separate cost critic).

No maintained safe-RL package installs beside the pinned torch (``omnisafe`` fails to
build), so this is a small layer over SB3's PPO: :class:`CostPenaltyVecEnv` (a
``VecEnvWrapper``, below ``VecNormalize``) subtracts :math:`\lambda c` from the reward,
:class:`LagrangianCallback` updates :math:`\lambda` and logs it.
"""

from __future__ import annotations

import math

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from aiauv_gym.errors import ConfigurationError


class LagrangeMultiplier:
    """Projected dual ascent on the multiplier of ``J_c <= cost_limit``.

    Args:
        cost_limit: Allowed cost per episode d (violating steps) [-], >= 0.
        lr: Step size eta of the ascent [1 / cost].
        initial: Starting lambda, >= 0.
        max_value: Upper bound of lambda.
    """

    def __init__(
        self, cost_limit: float, lr: float = 0.05, initial: float = 0.0, max_value: float = 100.0
    ) -> None:
        for name, v in (("cost_limit", cost_limit), ("initial", initial)):
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigurationError(f"{name} must be finite and >= 0, got {v}")
        if not (lr > 0 and max_value > 0):
            raise ConfigurationError(f"lr and max_value must be positive, got {lr}, {max_value}")
        self.cost_limit = float(cost_limit)
        self.lr = float(lr)
        self.max_value = float(max_value)
        self.value = float(initial)

    def update(self, mean_episode_cost: float) -> float:
        """One ascent step with the measured mean episode cost; returns the new lambda."""
        step = self.lr * (float(mean_episode_cost) - self.cost_limit)
        self.value = min(max(self.value + step, 0.0), self.max_value)
        return self.value


class CostPenaltyVecEnv(VecEnvWrapper):
    """Reward ``r - lambda * info["cost"]``; the raw reward stays in ``info["raw_reward"]``.

    Args:
        venv: The vectorised env (put ``VecNormalize`` above this wrapper).
        multiplier: The :class:`LagrangeMultiplier` whose current value is used.
    """

    def __init__(self, venv: VecEnv, multiplier: LagrangeMultiplier) -> None:
        super().__init__(venv)
        self.multiplier = multiplier

    def reset(self):
        """Reset every env."""
        return self.venv.reset()

    def step_wait(self):
        """Step and penalise the cost."""
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        for info, r in zip(infos, rewards, strict=True):
            info["raw_reward"] = float(r)
        return obs, rewards - self.multiplier.value * costs, dones, infos


class LagrangianCallback(BaseCallback):
    """Sum each episode's cost; after each rollout update lambda and log it.

    Logged scalars: ``lagrangian/lambda``, ``lagrangian/episode_cost`` (the mean that
    drove the update). Rollouts in which no episode finished leave lambda unchanged.
    """

    def __init__(self, multiplier: LagrangeMultiplier) -> None:
        super().__init__()
        self.multiplier = multiplier
        self._acc: np.ndarray | None = None
        self._finished: list[float] = []
        self.history: list[tuple[int, float, float]] = []

    def _on_training_start(self) -> None:
        self._acc = np.zeros(self.training_env.num_envs)

    def _on_step(self) -> bool:
        for i, (info, done) in enumerate(
            zip(self.locals["infos"], self.locals["dones"], strict=True)
        ):
            self._acc[i] += float(info.get("cost", 0.0))
            if done:
                self._finished.append(float(self._acc[i]))
                self._acc[i] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        if not self._finished:
            return
        mean_cost = float(np.mean(self._finished))
        self._finished = []
        value = self.multiplier.update(mean_cost)
        self.history.append((self.num_timesteps, mean_cost, value))
        self.logger.record("lagrangian/lambda", value)
        self.logger.record("lagrangian/episode_cost", mean_cost)
