"""Where the goal is believed to be, kept across an episode: dead reckoning plus a running fusion of estimates.

The agent keeps its own pose by dead reckoning from the actions it took (a turn is ``turn_degrees``, an
unblocked step ``forward_step``, read from the env's config as :class:`Motion`; a blocked step does not move, so
an env that slides along walls is refused: the odometry would drift without a word) and keeps the goal's position
in that odometry frame. Each new estimate of the goal's bearing and
distance is placed in the frame and fused into the kept position as a running average that forgets at rate
``memory``. So a direction seen clearly from afar still points the way when the goal is hidden behind a wall,
and one bad estimate does not turn the agent around.

:class:`ConfidentGoalMemory` fuses by how sure each estimate is instead (a Kalman filter over the network's
calibrated errors, :mod:`pipeline.relpose.confidence`), so that one clear sighting of the goal is kept across rooms.

The controller steers by it (:mod:`pipeline.relpose.controller`), and the learned agent reads it as an input
(:mod:`pipeline.relpose.agent`); both replay it identically over stored episodes and live ones. The agent may
also read its :class:`Trail`, the places it has been and its recent actions, kept in the same odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, NUM_ACTIONS, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.errors import NavpipeError


@dataclass(frozen=True)
class Motion:
    """What an action does in the env played: the turn and the step of its config, and whether a blocked step
    slides along the wall. Read from the env (:meth:`of`), never copied, so dead reckoning follows the env."""

    turn_degrees: float = ImageNavConfig.turn_degrees
    forward_step: float = ImageNavConfig.forward_step
    slide: bool = ImageNavConfig.slide

    @classmethod
    def of(cls, env_config: dict[str, Any] | None) -> Motion:
        """The motion of an env config (its fields, or the env's defaults for those it leaves out)."""
        get = (env_config or {}).get
        return cls(float(get("turn_degrees", cls.turn_degrees)), float(get("forward_step", cls.forward_step)),
                   bool(get("slide", cls.slide)))  # fmt: skip

    @classmethod
    def for_memory(cls, env_config: dict[str, Any] | None, memory: float, who: str) -> Motion:
        """The motion a goal memory of weight ``memory`` dead-reckons with in this env. With memory > 0 an env
        whose blocked steps move is refused: a step's displacement along the wall is not known from the action,
        so the kept goal would drift without a word."""
        motion = cls.of(env_config)
        if memory > 0 and motion.slide:
            raise NavpipeError(
                f"{who} keeps the goal by dead reckoning, which needs a blocked step to stay put, but the env "
                "slides along walls (slide=true): play it with slide=false, or with memory=0 (no dead reckoning)"
            )
        return motion


def taken(action: int | None) -> int | None:
    """The action taken last as :meth:`Odometry.move` reads it: None, or a negative id as stored for an episode's
    first step, is none."""
    return None if action is None or action < 0 else int(action)


class Odometry:
    """The agent's pose from its episode's start, dead-reckoned from the actions it took."""

    def __init__(self, motion: Motion | None = None):
        motion = motion or Motion()
        self.turn, self.forward_step = math.radians(motion.turn_degrees), motion.forward_step
        self.reset()

    def reset(self) -> None:
        self.pose = np.zeros(3)  # odometry (x, y, yaw) from the episode's start

    def move(self, action: int | None, collided: bool) -> None:
        """Dead-reckon the action taken last (None at the episode's start), blocked or not."""
        if action == MOVE_FORWARD and not collided:
            self.pose[:2] += self.forward_step * np.array([math.cos(self.pose[2]), math.sin(self.pose[2])])
        elif action in (TURN_LEFT, TURN_RIGHT):
            self.pose[2] += self.turn if action == TURN_LEFT else -self.turn


class GoalMemory(Odometry):
    """One episode's odometry pose and fused goal position."""

    def __init__(self, memory: float, motion: Motion | None = None):
        self.memory = memory
        super().__init__(motion)

    def reset(self) -> None:
        super().reset()
        self.goal: np.ndarray | None = None  # the fused goal position in the odometry frame
        self.weight = 0.0

    def fuse(self, bearing: float, distance: float) -> tuple[float, float]:
        """Fuse an estimate (bearing radians CCW from the heading, distance metres) and return the fused goal's
        bearing and distance from the current pose (the estimate itself when ``memory`` <= 0)."""
        if self.memory <= 0:
            return bearing, distance
        x, y, yaw = self.pose
        seen = np.array([x + distance * math.cos(yaw + bearing), y + distance * math.sin(yaw + bearing)])
        kept = self.memory * self.weight
        self.goal = seen if self.goal is None else (kept * self.goal + seen) / (kept + 1.0)
        self.weight = kept + 1.0
        dx, dy = self.goal - self.pose[:2]
        return wrap_angle(math.atan2(dy, dx) - yaw), math.hypot(dx, dy)

    def step(self, action: int | None, collided: bool, bearing: float, distance: float) -> tuple[float, float]:
        """One step: :meth:`move` by the action taken last (None, or a negative id as stored for an episode's
        first step: none), then :meth:`fuse` this step's estimate."""
        self.move(taken(action), bool(collided))
        return self.fuse(float(bearing), float(distance))


class ConfidentGoalMemory(Odometry):
    """One episode's odometry pose and the goal's position fused by how sure each estimate is: a Kalman filter of
    a goal that does not move, over estimates whose errors the network's confidence predicts.

    Each estimate (bearing, distance) and its expected errors (:class:`pipeline.relpose.confidence.ErrorModel`:
    sigma_b radians, sigma_d metres) is a point in the odometry frame with a covariance that is long along the ray
    (sigma_d) and wide across it (distance x sigma_b): a far estimate is uncertain across, a blurred one along.
    The fused goal is the information-weighted mean of the estimates, so one confident sighting outweighs many
    vague ones and keeps its weight across rooms, and a near, confident estimate takes over from a far one.

    Two things keep it honest where the errors are not what the model says. Successive estimates of one place
    err together (the same view, one step apart), so before each update the fused covariance grows by
    ``drift``^2 (m^2) a step: their evidence adds up less than independent estimates would. And an estimate
    that disagrees with the fused goal beyond the ``gate`` (squared Mahalanobis distance, chi-square of 2 degrees
    of freedom) replaces it if it is the surer of the two and is dropped if not: biased far estimates then cannot
    pull a confident sighting away, nor can the memory keep a confident wrong belief once it sees the goal better.
    """

    def __init__(self, drift: float = 0.05, gate: float = 13.8, motion: Motion | None = None):
        self.drift, self.gate = drift, gate
        super().__init__(motion)

    def reset(self) -> None:
        super().reset()
        self.goal: np.ndarray | None = None  # the fused goal position in the odometry frame
        self.covariance = np.full((2, 2), np.nan)  # its covariance (m^2), NaN before the first estimate

    def spread(self) -> float:
        """The fused goal's positional uncertainty in metres (the root of its covariance's trace)."""
        return float(math.sqrt(np.trace(self.covariance))) if self.goal is not None else math.inf

    def _seen(self, bearing: float, distance: float, bearing_error: float, distance_error: float):
        """The estimate as a point of the odometry frame and its covariance."""
        x, y, yaw = self.pose
        angle = yaw + bearing
        ray = np.array([math.cos(angle), math.sin(angle)])
        across = np.array([-ray[1], ray[0]])
        sigma_across = max(distance, distance_error) * math.tan(min(bearing_error, 1.4))
        covariance = distance_error**2 * np.outer(ray, ray) + sigma_across**2 * np.outer(across, across)
        return np.array([x, y]) + distance * ray, covariance + 1e-6 * np.eye(2)

    def fuse(self, bearing: float, distance: float, bearing_error: float, distance_error: float) -> tuple[float, float]:
        """Fuse an estimate (bearing radians CCW from the heading, distance metres) with its expected errors
        (radians, metres); the fused goal's bearing and distance from the current pose."""
        seen, noise = self._seen(bearing, distance, bearing_error, distance_error)
        if self.goal is None:
            self.goal, self.covariance = seen, noise
        else:
            prior = self.covariance + self.drift**2 * np.eye(2)
            gap = seen - self.goal
            total = prior + noise
            if float(gap @ np.linalg.solve(total, gap)) > self.gate:
                if np.trace(noise) < np.trace(prior):  # the surer of two that disagree wins
                    self.goal, self.covariance = seen, noise
                else:
                    self.covariance = prior
            else:
                gain = prior @ np.linalg.inv(total)
                self.goal = self.goal + gain @ gap
                self.covariance = (np.eye(2) - gain) @ prior
        dx, dy = self.goal - self.pose[:2]
        return wrap_angle(math.atan2(dy, dx) - self.pose[2]), math.hypot(dx, dy)

    def step(
        self, action: int | None, collided: bool, bearing: float, distance: float, bearing_error: float,
        distance_error: float,
    ) -> tuple[float, float]:  # fmt: skip
        """One step: :meth:`move` by the action taken last (None or negative: none), then :meth:`fuse`."""
        self.move(taken(action), bool(collided))
        return self.fuse(float(bearing), float(distance), float(bearing_error), float(distance_error))


class Trail(Odometry):
    """Where the agent has been and what it did lately, kept by the same odometry: what a policy needs to tell
    that it is stuck against a wall, turning on the spot or walking a loop, none of which one step shows.

    Each step gives :data:`TRAIL_DIM` numbers: for each of :data:`SECTORS` equal sectors around the agent
    (sector 0 straight ahead, counter-clockwise), how many of its earlier positions lie in that direction within
    ``RADIUS`` metres, then how many lie within ``HERE`` metres of where it stands (both log-scaled to [0, 1]),
    the share of recent steps that were blocked and the recent share of each action (running averages at rate
    ``RATE``)."""

    SECTORS, RADIUS, HERE, RATE, CAP = 8, 2.0, 0.5, 0.8, 64

    def reset(self) -> None:
        super().reset()
        self.visited: list[tuple[float, float]] = []
        self.blocked = 0.0
        self.actions = np.zeros(NUM_ACTIONS)

    def step(self, action: int | None, collided: bool) -> np.ndarray:
        """Move by the action taken last (None, or a negative id: none, at an episode's first step), then the
        trail's features at the pose reached (the position reached is added after they are read)."""
        action = taken(action)
        self.move(action, bool(collided))
        self.blocked = self.RATE * self.blocked + (1 - self.RATE) * float(collided)
        if action is not None:
            self.actions *= self.RATE
            self.actions[action] += 1 - self.RATE
        x, y, yaw = self.pose
        sectors, here = np.zeros(self.SECTORS), 0
        if self.visited:
            offset = np.asarray(self.visited) - (x, y)
            distance = np.hypot(offset[:, 0], offset[:, 1])
            here = int((distance < self.HERE).sum())
            around = (distance >= self.HERE) & (distance < self.RADIUS)
            width = 2 * math.pi / self.SECTORS
            bearing = np.arctan2(offset[around, 1], offset[around, 0]) - yaw
            sector = np.floor(np.mod(bearing + width / 2, 2 * math.pi) / width).astype(np.int64) % self.SECTORS
            sectors = np.bincount(sector, minlength=self.SECTORS).astype(np.float64)
        self.visited.append((float(x), float(y)))
        scale = math.log1p(self.CAP)
        counts = np.minimum(np.log1p(np.append(sectors, here)) / scale, 1.0)
        return np.concatenate([counts, [self.blocked], self.actions]).astype(np.float32)


TRAIL_DIM = Trail.SECTORS + 1 + 1 + NUM_ACTIONS


def replay_trail(trail: Trail, prev_action: np.ndarray, collided: np.ndarray) -> np.ndarray:
    """(T, TRAIL_DIM) the trail's features over one episode's steps, from its start."""
    trail.reset()
    if len(prev_action) == 0:
        return np.zeros((0, TRAIL_DIM), np.float32)
    return np.stack([trail.step(int(a), bool(h)) for a, h in zip(prev_action, collided, strict=True)])
