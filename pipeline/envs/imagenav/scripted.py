"""Scripted ImageNav policies on one env: the oracle (a geodesic follower) and a random walker.

Both act on one env (``env.unwrapped`` of a ``navpipe/ImageNav-v0``). The oracle reads privileged state (the
geodesic field of the episode's goal), so it is a reference for what the task allows, never a learner input.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.env import ImageNavEnv


class GeodesicFollower:
    """Greedy geodesic follower, like habitat's ShortestPathFollower on our grid.

    Among the headings reachable by whole turns, pick the one whose forward step lowers the geodesic distance
    most; move forward if it is the current heading, else turn towards it. Stop once within ``stop_distance``
    (a margin inside the 1 m success radius, so that rounding never turns a success into a failure).
    """

    deterministic = True

    def __init__(self, env, stop_distance: float | None = None):
        self.env: ImageNavEnv = env.unwrapped
        cfg = self.env.config
        self.stop_distance = stop_distance if stop_distance is not None else cfg.success_distance - cfg.forward_step
        self.turn = math.radians(cfg.turn_degrees)
        self.n_turns = int(round(math.pi / self.turn))

    def act(self, obs=None, info=None) -> int:
        env = self.env
        x, y, yaw = env.pose
        here = env.geodesic(x, y)
        if here <= self.stop_distance:
            return STOP
        step = env.config.forward_step
        best_k, best_value = 0, math.inf
        # k = 0 first, then +-1, +-2, ...: ties go to the smallest turn.
        for k in sorted(range(-self.n_turns + 1, self.n_turns + 1), key=lambda k: (abs(k), -k)):
            heading = wrap_angle(yaw + k * self.turn)
            nx, ny = x + step * math.cos(heading), y + step * math.sin(heading)
            if not env.segment_free(x, y, nx, ny):
                continue
            value = env.geodesic(nx, ny)
            if value < best_value - 1e-9:
                best_k, best_value = k, value
        if best_value >= here and here <= env.config.success_distance:
            return STOP  # no step gets closer and we already count as arrived
        if best_k == 0:
            return MOVE_FORWARD
        return TURN_LEFT if best_k > 0 else TURN_RIGHT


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
