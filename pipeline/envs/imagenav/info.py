"""The info dict of an ImageNav step, once, for N worlds: the single env reads world 0 of it, the native vector
env all of them, so the two report the same keys with the same values and the store writes the same fields.

Labels and privileged state (the geodesic follower's action, the goal's distance and bearing, the pose, the
room type each view looks at) are stored at every step whatever policy acts; they are never policy inputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pipeline.envs.imagenav import rules
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.episodes import EpisodeSpec
from pipeline.envs.imagenav.world_grids import WorldGrids


def world_infos(
    grids: WorldGrids,
    cfg: ImageNavConfig,
    episodes: Sequence[EpisodeSpec],
    episode_arrays: dict[str, np.ndarray],
    state: dict[str, np.ndarray],
    success: np.ndarray,
    collided: np.ndarray,
    done: np.ndarray,
) -> dict[str, np.ndarray]:
    """Every key of an ImageNav info, each an array over the N worlds.

    ``episode_arrays``: each world's episode as ``start_pose`` (N, 3), ``goal_pose`` (N, 3) and ``d0`` (N,),
    kept by the env between steps; ``state``: ``pose`` (N, 3), ``distance``, ``path_length``, ``steps`` and
    ``scene_id`` (N,). SPL is reported when an episode is ``done``, 0 before.
    """
    pose, goal, d0 = state["pose"], episode_arrays["goal_pose"], episode_arrays["d0"]
    goal_distance, goal_bearing = rules.goal_in_agent_frame(pose, goal)
    spl = np.where(done, rules.spl(success, d0, state["path_length"]), 0.0)
    return {
        "geodesic_distance": state["distance"].astype(np.float64),
        "oracle_action": rules.follower_actions(grids, pose, cfg),
        "goal_distance": goal_distance,
        "goal_bearing": goal_bearing,
        "success": np.asarray(success, bool).copy(),
        "spl": spl.astype(np.float64),
        "path_length": state["path_length"].astype(np.float64),
        "collided": np.asarray(collided, bool).copy(),
        "room_type": grids.view_room_types(pose),
        "pose": pose.astype(np.float64),
        "scene_id": state["scene_id"].astype(np.int64),
        "split": np.array([e.split for e in episodes], dtype=object),
        "difficulty": np.array([e.difficulty for e in episodes], dtype=object),
        "episode_id": np.array([e.episode_id for e in episodes], dtype=object),
        "episode_seed": np.array([e.seed for e in episodes], np.int64),
        "start_pose": episode_arrays["start_pose"].copy(),
        "goal_pose": goal.astype(np.float64),
        "geodesic_start_distance": d0.astype(np.float64),
        "steps": state["steps"].astype(np.int64),
    }


def one_world(info: dict[str, np.ndarray], i: int = 0) -> dict[str, Any]:
    """World ``i``'s info as a single env gives it: a per-world scalar as a Python value, a vector as an array."""
    out = {}
    for key, values in info.items():
        value = values[i]
        out[key] = value.copy() if values.ndim > 1 else value.item() if isinstance(value, np.generic) else value
    return out
