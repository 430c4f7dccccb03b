"""Where the goal is believed to be, kept across an episode: dead reckoning plus a running fusion of estimates.

The agent keeps its own pose by dead reckoning from the actions it took (a turn is ``turn_degrees``, an
unblocked step ``forward_step``, read from the env's config as :class:`Motion`; a blocked step does not move, so
an env that slides along walls is refused: the odometry would drift without a word) and keeps the goal's position
in that odometry frame. Each new estimate of the goal's bearing and
distance is placed in the frame and fused into the kept position as a running average that forgets at rate
``memory``. So a direction seen clearly from afar still points the way when the goal is hidden behind a wall,
and one bad estimate does not turn the agent around.

The controller steers by it (:mod:`pipeline.relpose.controller`), and the learned agent reads it as an input
(:mod:`pipeline.relpose.agent`); both replay it identically over stored episodes and live ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT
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


class GoalMemory:
    """One episode's odometry pose and fused goal position."""

    def __init__(self, memory: float, motion: Motion | None = None):
        motion = motion or Motion()
        self.memory, self.turn, self.forward_step = memory, math.radians(motion.turn_degrees), motion.forward_step
        self.reset()

    def reset(self) -> None:
        self.pose = np.zeros(3)  # odometry (x, y, yaw) from the episode's start
        self.goal: np.ndarray | None = None  # the fused goal position in the odometry frame
        self.weight = 0.0

    def move(self, action: int | None, collided: bool) -> None:
        """Dead-reckon the action taken last (None at the episode's start), blocked or not."""
        if action == MOVE_FORWARD and not collided:
            self.pose[:2] += self.forward_step * np.array([math.cos(self.pose[2]), math.sin(self.pose[2])])
        elif action in (TURN_LEFT, TURN_RIGHT):
            self.pose[2] += self.turn if action == TURN_LEFT else -self.turn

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
        self.move(None if action is None or action < 0 else int(action), bool(collided))
        return self.fuse(float(bearing), float(distance))
