"""The seed's three IceMaze reward functions, as plain functions over one episode's stored values.

Each takes ``distances``, the distance to the goal at reset followed by the distance after each step (so T steps
give T + 1 values: ``info["distance_to_goal"]`` from ``reset`` and from every ``step``), and returns the T
rewards. The env computes its reward with these same functions, so a learner that recomputes rewards from a stored
episode gets exactly what the actor got, for whichever reward it trains on.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

GOAL_REWARD = 1.0
PENALTY = -2.0


def sparse(distances: ArrayLike, moved: ArrayLike, goal_radius: float) -> np.ndarray:
    """Seed reward 1: +1 when the agent reaches the goal, -2 when it stays stationary, 0 otherwise.

    ``moved[t]`` is ``info["moved"]`` of step t. Reaching the goal wins over not moving on the same step.
    """
    d = np.asarray(distances, dtype=np.float64)[1:]
    moved = np.asarray(moved, dtype=bool)
    if moved.shape != d.shape:
        raise ValueError(f"moved has {moved.size} steps but distances imply {d.size}")
    return np.where(d <= goal_radius, GOAL_REWARD, np.where(moved, 0.0, PENALTY))


def progress(distances: ArrayLike) -> np.ndarray:
    """Seed reward 2: +1 when the step decreased the distance to the goal, -2 when it did not."""
    d = np.asarray(distances, dtype=np.float64)
    return np.where(d[1:] < d[:-1], GOAL_REWARD, PENALTY)


def min_distance(distances: ArrayLike) -> np.ndarray:
    """Seed reward 3: +1 for a new minimum distance to the goal, -2 if the distance increased, 0 otherwise.

    Only new minima pay, so moving sideways (neither closer than ever nor further than before) costs nothing.
    """
    d = np.asarray(distances, dtype=np.float64)
    best_before = np.minimum.accumulate(d)[:-1]
    return np.where(d[1:] < best_before, GOAL_REWARD, np.where(d[1:] > d[:-1], PENALTY, 0.0))


REWARDS: dict[str, Callable[..., np.ndarray]] = {
    "sparse": sparse,
    "progress": progress,
    "min_distance": min_distance,
}


def seed_rewards(name: str, distances: ArrayLike, moved: ArrayLike, goal_radius: float) -> np.ndarray:
    """Rewards of one episode under the reward function ``name`` (a key of :data:`REWARDS`)."""
    if name == "sparse":
        return sparse(distances, moved, goal_radius)
    if name in REWARDS:
        return REWARDS[name](distances)
    raise ValueError(f"unknown reward {name!r}; pick one of {sorted(REWARDS)}")
