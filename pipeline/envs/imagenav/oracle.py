"""The goal's distance and bearing from one pose, for code that handles one agent at a time (the synthetic env,
imitation's targets). It is :func:`pipeline.envs.imagenav.rules.goal_in_agent_frame` at N = 1, the label ImageNav
stores as ``info["goal_distance"]`` / ``info["goal_bearing"]``; the oracle's action is
:func:`pipeline.envs.imagenav.rules.follower_actions`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.envs.imagenav import rules


def goal_in_agent_frame(pose: Sequence[float], goal: Sequence[float]) -> tuple[float, float]:
    """(distance, bearing) of the goal position from the agent: bearing in radians, counter-clockwise from its
    heading, in [-pi, pi)."""
    poses = np.asarray(pose, dtype=np.float64)[None, :3]
    goals = np.asarray(goal, dtype=np.float64)[None, :2]
    distance, bearing = rules.goal_in_agent_frame(poses, goals)
    return float(distance[0]), float(bearing[0])
