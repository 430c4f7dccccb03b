"""Rewards recomputed from what an episode stored, so one dataset serves every reward variant (docs/ARCHITECTURE.md 5).

ImageNav (paper eq. 2 and 3): ``dense`` = success_reward * success - (d_{t+1} - d_t) + slack, ``sparse`` =
success_reward * success + slack, with d the geodesic distance before and after the step and success true
only on a STOP within the success distance. IceMaze: the seed's three functions, from
``pipeline.envs.icemaze.rewards`` (the env computes its own reward with the same functions).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.errors import NavpipeError
from pipeline.store import Episode

IMAGENAV_REWARDS = ("dense", "sparse")


def imagenav_rewards(episode: Episode, reward: str, env_config: dict[str, Any]) -> np.ndarray:
    """(T,) float32 rewards of an ImageNav episode under ``reward``."""
    if reward not in IMAGENAV_REWARDS:
        raise NavpipeError(f"reward={reward!r} is not an ImageNav reward; use one of {list(IMAGENAV_REWARDS)}")
    success = episode.next_info("success").astype(np.float64).reshape(-1)
    rewards = env_config.get("success_reward", 2.5) * success + env_config.get("slack_reward", -0.01)
    if reward == "dense":
        before = episode.data["info.geodesic_distance"].astype(np.float64).reshape(-1)
        after = episode.next_info("geodesic_distance").astype(np.float64).reshape(-1)
        rewards = rewards - (after - before)
    return rewards.astype(np.float32)


def icemaze_rewards(episode: Episode, reward: str, env_config: dict[str, Any]) -> np.ndarray:
    from pipeline.envs.icemaze.rewards import REWARDS, seed_rewards

    if reward not in REWARDS:
        raise NavpipeError(f"reward={reward!r} is not an IceMaze reward; use one of {sorted(REWARDS)}")
    before = episode.data["info.distance_to_goal"].astype(np.float64).reshape(-1)
    after = episode.next_info("distance_to_goal").astype(np.float64).reshape(-1)
    distances = np.concatenate([before[:1], after])
    moved = episode.next_info("moved").astype(bool).reshape(-1)
    goal_radius = float(env_config.get("goal_radius", 0.5))
    return seed_rewards(reward, distances, moved, goal_radius).astype(np.float32)


def episode_rewards(env: str, episode: Episode, reward: str, env_config: dict[str, Any]) -> np.ndarray:
    if env == "imagenav":
        return imagenav_rewards(episode, reward, env_config)
    if env == "icemaze":
        return icemaze_rewards(episode, reward, env_config)
    raise NavpipeError(f"no reward functions for env {env!r}")
