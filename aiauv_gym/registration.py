"""Registration of the environment ids with Gymnasium.

``import aiauv_gym`` calls :func:`register_envs`; it may be called again safely.
Every id gets :class:`aiauv_gym.wrappers.safe_rl.EpisodeCost` after the time limit
(``info["episode_cost"]`` on the step that ends an episode).
"""

from __future__ import annotations

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

MAX_EPISODE_STEPS = 600
"""Episode length [steps]: 60 s at the default control period of 0.1 s."""

ENV_IDS = {
    "aiauv_gym/AIAUVReach-v1": "aiauv_gym.envs.reach:AIAUVReachEnv",
    "aiauv_gym/AIAUVStationKeeping-v1": "aiauv_gym.envs.station_keeping:AIAUVStationKeepingEnv",
}
"""Registered ids and their entry points."""

EPISODE_COST = WrapperSpec("EpisodeCost", "aiauv_gym.wrappers.safe_rl:EpisodeCost", {})
"""Wrapper every id gets: the episode's summed cost in the info of its last step."""


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` (no-op for ids already registered)."""
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                max_episode_steps=MAX_EPISODE_STEPS,
                additional_wrappers=(EPISODE_COST,),
            )
