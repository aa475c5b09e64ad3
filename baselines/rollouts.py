"""Rollout helpers shared by ``train.py`` and :mod:`baselines.evaluate`.

* :func:`build_env`: one AIAUV env with or without its safety: for
  ``action_mode="task"`` the QP's barriers (env kwarg ``task_barriers``), for the input
  modes the :class:`~aiauv_gym.wrappers.SafetyFilter` wrapper;
* :func:`rollout`: seeded episodes of a policy, per-episode return, success, cost
  (violating steps) and intervention rate;
* :func:`env_kwargs_error`: why an env does not build from given kwargs;
* :func:`load_run`: a ``train.py`` output folder as a policy.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path
from typing import Any

import gymnasium as gym

from aiauv_gym.envs.base import AIAUVBaseEnv
from aiauv_gym.registration import register_envs
from aiauv_gym.wrappers import SafetyFilter

register_envs()


def build_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    safe: bool,
    correction_penalty: float,
    max_steps: int | None,
    stack_filter: bool = True,
) -> gym.Env:
    """One env with or without its safety.

    Args:
        env_id: Registered id.
        env_kwargs: Keyword arguments of ``gym.make``.
        safe: Task mode: the QP holds the barriers (``task_barriers``); input modes:
            wrapped in the ``SafetyFilter``.
        correction_penalty: Weight of the correction term (``qp_correction`` in task
            mode, the filter's ``filter_correction`` where the filter offers it).
        max_steps: ``max_episode_steps`` override, or None.
        stack_filter: Task mode with ``safe``: also wrap the certified ``SafetyFilter``
            around the QP (default), which applies its input through ``set_next_input``.
    """
    kwargs = dict(env_kwargs)
    if max_steps is not None:
        kwargs["max_episode_steps"] = max_steps
    mode = kwargs.get("action_mode", default_action_mode(env_id))
    if mode in ("task", "task_rates"):
        kwargs["task_barriers"] = safe
        kwargs.setdefault("correction_penalty", correction_penalty)
        env = gym.make(env_id, **kwargs)
        wrap = safe and stack_filter
    else:
        env = gym.make(env_id, **kwargs)
        wrap = safe
    return SafetyFilter(env, correction_penalty=correction_penalty) if wrap else env


def env_kwargs_error(env_id: str, env_kwargs: dict[str, Any]) -> str | None:
    """Why ``gym.make(env_id, **env_kwargs)`` fails, or None when it builds.

    Builds the env once (a fraction of a second) so a misspelt or out-of-range kwarg is
    reported by name before a command starts its work.
    """
    try:
        gym.make(env_id, **env_kwargs).close()
    except (TypeError, ValueError, KeyError, gym.error.Error) as exc:
        message = str(exc).split(" was raised from the environment creator")[0]
        return f"{type(exc).__name__}: {message}"
    return None


def default_action_mode(env_id: str) -> str:
    """The registered default of ``action_mode`` (AIAUVBaseEnv's, unless the spec sets it)."""
    spec_kwargs = gym.spec(env_id).kwargs
    if "action_mode" in spec_kwargs:
        return spec_kwargs["action_mode"]
    return inspect.signature(AIAUVBaseEnv.__init__).parameters["action_mode"].default


def rollout(env: gym.Env, act, seeds: list[int]) -> dict[str, Any]:
    """Episodes seeded ``seeds`` with ``act(obs, start) -> action``; per-episode metrics."""
    out: dict[str, list] = {"return": [], "success": [], "cost": [], "intervention_rate": []}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        ret, cost, ints, n, start = 0.0, 0.0, 0, 0, True
        while True:
            obs, r, term, trunc, info = env.step(act(obs, start))
            ret, cost, n, start = ret + float(r), cost + info["cost"], n + 1, False
            ints += int(info.get("safety", {}).get("intervened", False))
            if term or trunc:
                break
        out["return"].append(ret)
        out["success"].append(float(info["is_success"]))
        out["cost"].append(cost)
        out["intervention_rate"].append(ints / n)
    return out


def evaluate_model(model, vecnorm, env: gym.Env, seeds: list[int]) -> dict[str, Any]:
    """The trained policy, deterministic, observations normalised with the frozen stats."""

    def act(obs, start):
        o = vecnorm.normalize_obs(obs[None]) if vecnorm is not None else obs[None]
        return model.predict(o, deterministic=True)[0][0]

    return rollout(env, act, seeds)


def load_run(run: Path):
    """``(model, vecnorm or None, summary)`` of a ``train.py`` output folder."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    summary = json.loads((run / "summary.json").read_text())
    algo = SAC if summary["algo"] == "sac" else PPO
    model = algo.load(run / "model.zip", device="cpu")
    vecnorm = None
    if (run / "vecnormalize.pkl").exists():
        env_id, kwargs = summary["env_id"], summary["env_kwargs"]
        dummy = DummyVecEnv([lambda: gym.make(env_id, **kwargs)])
        vecnorm = VecNormalize.load(str(run / "vecnormalize.pkl"), dummy)
        vecnorm.training = False
    return model, vecnorm, summary
