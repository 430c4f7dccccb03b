"""Scripted ImageNav policies on one env: the oracle (a geodesic follower) and a random walker.

Both act on one env (``env.unwrapped`` of a ``navpipe/ImageNav-v1``). The oracle reads privileged state (the
geodesic field of the episode's goal), so it is a reference for what the task allows, never a learner input.
"""

from __future__ import annotations

import numpy as np

from pipeline.envs.imagenav import rules
from pipeline.envs.imagenav.env import ImageNavEnv


class GeodesicFollower:
    """Plays :func:`pipeline.envs.imagenav.rules.follower_actions` on the env's world, the action the env also
    stores as ``info["oracle_action"]`` (with the default ``stop_distance``)."""

    deterministic = True

    def __init__(self, env, stop_distance: float | None = None):
        self.env: ImageNavEnv = env.unwrapped
        self.stop_distance = stop_distance  # None: the rule's default, one forward step inside the success radius

    def act(self, obs=None, info=None) -> int:
        env = self.env
        return int(rules.follower_actions(env.grids, env.pose[None], env.config, self.stop_distance)[0])


class RandomWalker:
    """Uniform random actions; ``probs`` sets other odds (e.g. a rare STOP for long random walks)."""

    deterministic = False

    def __init__(self, env=None, seed: int | None = None, probs: tuple[float, ...] = (0.25, 0.25, 0.25, 0.25)):
        if len(probs) != 4 or abs(sum(probs) - 1.0) > 1e-6 or min(probs) < 0:
            raise ValueError(f"probs={probs} must be 4 non-negative numbers summing to 1")
        self.probs = np.asarray(probs, dtype=np.float64)
        self.rng = np.random.default_rng(seed)

    def act(self, obs=None, info=None) -> int:
        return int(self.rng.choice(4, p=self.probs))

    def log_prob(self, action: int) -> float:
        return float(np.log(self.probs[action]))
