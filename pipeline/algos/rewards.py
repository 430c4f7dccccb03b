"""Rewards recomputed from what an episode stored, so one dataset serves every reward variant (docs/ARCHITECTURE.md 5).

Each env's own reward functions do the arithmetic, so a recomputed reward is the one the actor got: ImageNav's
:func:`pipeline.envs.imagenav.rules.rewards` (paper eq. 2 and 3, the constants from the stored env config, the
defaults from ``ImageNavConfig``), from the geodesic distance before and after each step and its success;
IceMaze's seed functions, from ``pipeline.envs.icemaze.rewards``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.errors import NavpipeError
from pipeline.store import Episode


def imagenav_rewards(episode: Episode, reward: str, env_config: dict[str, Any]) -> np.ndarray:
    """(T,) float32 rewards of an ImageNav episode under ``reward``, with ``env_config``'s reward constants."""
    from pipeline.envs.imagenav import rules
    from pipeline.envs.imagenav.config import REWARDS, ImageNavConfig, make_config

    if reward not in REWARDS:
        raise NavpipeError(f"reward={reward!r} is not an ImageNav reward; use one of {list(REWARDS)}")
    success = episode.next_info("success").astype(bool).reshape(-1)
    before = episode.data["info.geodesic_distance"].astype(np.float64).reshape(-1)
    after = episode.next_info("geodesic_distance").astype(np.float64).reshape(-1)
    # The reward constants are ImageNav's fields; a config of ImageNav's stand-in (pipeline/envs/synthetic.py,
    # which plays by the same rules) also holds fields of its own (step_seconds), which no reward reads.
    names = {f.name for f in dataclasses.fields(ImageNavConfig)}
    cfg = make_config({k: v for k, v in env_config.items() if k in names})
    return rules.rewards(cfg, success, before, after, kind=reward).astype(np.float32)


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


# Each trainable env's recomputation, by its registry name (pipeline/actors/envs.py).
RECOMPUTE: dict[str, Callable[[Episode, str, dict[str, Any]], np.ndarray]] = {
    "imagenav": imagenav_rewards,
    "icemaze": icemaze_rewards,
}


def episode_rewards(env: str, episode: Episode, reward: str, env_config: dict[str, Any]) -> np.ndarray:
    """(T,) rewards of a stored episode of ``env`` under ``reward``."""
    if env not in RECOMPUTE:
        raise NavpipeError(f"no reward functions for env {env!r}")
    return RECOMPUTE[env](episode, reward, env_config)
