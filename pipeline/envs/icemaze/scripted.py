"""Two scripted reference policies that know the map (but not which ramp is icy), and a runner for them.

Together they show what the seed's task asks of a learner: always taking the same hallway reaches the goal only
when that hallway happens to be dry (about half the episodes), while noticing that one is making no progress,
turning back and taking the other hallway reaches it almost always. That takes memory and adaptation.
Both steer with the privileged ``info["pose"]``; they are references, not agents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.icemaze.maze import HALLWAYS, MazeLayout

WAYPOINT_RADIUS = 0.35  # m; a waypoint closer than this counts as reached


def steer(pose: np.ndarray, target: tuple[float, float], cruise: float) -> np.ndarray:
    """Velocity command [vx, vy, yaw_rate] that drives from ``pose`` (x, y, yaw) towards ``target``.

    Turns on the spot when the target is far off to the side; walks backwards when it is behind, because
    turning round on ice is what makes this robot fall.
    """
    x, y, yaw = pose
    bearing = math.atan2(target[1] - y, target[0] - x)
    error = wrap_angle(bearing - yaw)
    backwards = abs(error) > 2.3
    if backwards:
        error = wrap_angle(error - math.pi)
    # A control step lasts 0.75 s, so a gain of 1 closes three quarters of the heading error per step.
    yaw_rate = float(np.clip(1.0 * error, -1.0, 1.0))
    speed = cruise * max(0.0, math.cos(error)) ** 2 if abs(error) < 0.6 else 0.0
    return np.array([-speed if backwards else speed, 0.0, yaw_rate], dtype=np.float32)


@dataclass
class FixedHallwayPolicy:
    """Always takes ``hallway``, whatever happens: blocked by ice, it keeps walking into the ramp."""

    layout: MazeLayout
    hallway: str = "right"
    cruise: float = 0.45
    waypoints: list[tuple[float, float]] = field(default_factory=list)

    def reset(self, info: dict[str, Any]) -> None:
        self.waypoints = self.layout.route(self.hallway)

    def __call__(self, info: dict[str, Any]) -> np.ndarray:
        return _follow(self.waypoints, info["pose"], self.cruise)


@dataclass
class AdaptiveHallwayPolicy:
    """Takes the nearer hallway; if it makes no progress inside it for ``patience`` steps, it backs out to the
    top hall and takes the other one (the seed's "optimal policy recognizes it is stuck on ice")."""

    layout: MazeLayout
    cruise: float = 0.45
    patience: int = 3  # steps without progress before giving up on a hallway
    min_progress: float = 0.2  # m towards the next waypoint over ``patience`` steps that counts as progress
    waypoints: list[tuple[float, float]] = field(default_factory=list)
    hallway: str = ""
    turned_back: bool = False
    history: list[float] = field(default_factory=list)

    def reset(self, info: dict[str, Any]) -> None:
        pose = info["pose"]
        self.hallway = min(HALLWAYS, key=lambda h: _path_length([tuple(pose[:2]), *self.layout.route(h)]))
        self.waypoints = self.layout.route(self.hallway)
        self.turned_back = False
        self.history = []

    def __call__(self, info: dict[str, Any]) -> np.ndarray:
        pose = info["pose"]
        _drop_reached(self.waypoints, pose)
        if not self.turned_back and self.waypoints and self.layout.hallway_of(pose[0], pose[1]) == self.hallway:
            self.history.append(math.dist(pose[:2], self.waypoints[0]))
            recent = self.history[-(self.patience + 1) :]
            if len(recent) > self.patience and recent[0] - recent[-1] < self.min_progress:
                self._turn_back()
        return _follow(self.waypoints, pose, self.cruise)

    def _turn_back(self) -> None:
        """Back out of the blocked hallway to the top hall, then go down the other one."""
        other = "left" if self.hallway == "right" else "right"
        entrance = self.layout.route(self.hallway)[0]
        self.waypoints = [entrance, *self.layout.route(other)]
        self.hallway = other
        self.turned_back = True


def _path_length(points: list[tuple[float, float]]) -> float:
    return sum(math.dist(a, b) for a, b in zip(points, points[1:], strict=False))


def _drop_reached(waypoints: list[tuple[float, float]], pose: np.ndarray) -> None:
    while len(waypoints) > 1 and math.dist(pose[:2], waypoints[0]) < WAYPOINT_RADIUS:
        waypoints.pop(0)


def _follow(waypoints: list[tuple[float, float]], pose: np.ndarray, cruise: float) -> np.ndarray:
    _drop_reached(waypoints, pose)
    return steer(pose, waypoints[0], cruise)


@dataclass
class EpisodeResult:
    """What a scripted episode did: its outcome and its path (for the README picture)."""

    seed: int
    icy_hallway: str
    termination: str
    steps: int
    path: np.ndarray  # (steps + 1, 2) x, y

    @property
    def success(self) -> bool:
        return self.termination == "goal"


def run_episode(
    env: gym.Env, policy: FixedHallwayPolicy | AdaptiveHallwayPolicy, seed: int, options: dict | None = None
) -> EpisodeResult:
    """Play one episode of ``policy`` in ``env`` from ``reset(seed=seed)``."""
    _, info = env.reset(seed=seed, options=options)
    policy.reset(info)
    path = [info["pose"][:2].copy()]
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(policy(info))
        steps += 1
        path.append(info["pose"][:2].copy())
        if terminated or truncated:
            break
    return EpisodeResult(seed, info["icy_hallway"], info["termination"], steps, np.array(path))
