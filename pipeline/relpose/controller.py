"""ImageNav by relative pose: a controller that turns toward where the goal lies, walks, gets around walls and
stops when the goal is near; as a policy the actors play (``navpipe eval/collect --policy <relpose checkpoint>``).

The controller (:class:`PoseController`) acts on an estimate of the goal's bearing and distance, whoever makes
it: :class:`RelPosePolicy` takes it from the relative-pose network (the goal panorama encoded once per episode,
the current panorama every step); :class:`TruePosePolicy` reads the true one from ``info`` (privileged: the
ceiling a perfect estimate would reach, never a deployable agent).

Memory (``memory`` > 0): the controller keeps where it believes the goal is, in the frame of its own odometry
(dead reckoning from the actions it took: a turn is ``turn_degrees``, an unblocked step ``forward_step``, as the
env defines them), and fuses each new estimate into it as a running average that forgets at rate ``memory``. So a
direction seen clearly from afar still steers when the goal is hidden behind a wall, and one bad estimate does not
turn the agent around.

Getting around walls: a blocked step starts an escape, which turns away by ``escape_turns`` turns (toward the
goal's side first, and away from the side the previous escape took after a second collision) and then walks up to
``escape_steps`` steps before it looks at the estimate again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.models.relpose import RelPoseNet
from pipeline.policy import PolicyOutput
from pipeline.relpose.geometry import column_to_angle, to_strip
from pipeline.relpose.loss import circular_peak, expected_distance


@dataclass(frozen=True)
class ControllerConfig:
    """The controller's thresholds; tuned on training scenes only."""

    turn_threshold_deg: float = 15.0  # turn toward the goal when it is further off the heading than this
    stop_distance: float = 0.6  # STOP when the estimated distance is below this (success radius: 1.0 m)
    stop_patience: int = 1  # consecutive steps under stop_distance before STOP
    escape_turns: int = 9  # turns (10 degrees each) away from a wall after a blocked step
    escape_steps: int = 4  # forward steps of an escape before the estimate steers again
    min_steps: int = 0  # never STOP before this many steps
    memory: float = 0.9  # 0: act on each step's estimate alone; else the weight kept of the fused goal per step
    turn_degrees: float = 10.0  # the env's turn and step (ImageNavConfig), for dead reckoning
    forward_step: float = 0.25


class PoseController:
    """One sub-env's controller state: the escape in progress, and how long the goal has looked near."""

    def __init__(self, cfg: ControllerConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.plan: list[int] = []  # actions of the escape in progress
        self.near = 0
        self.steps = 0
        self.last_side = 0  # +1 left, -1 right: the side the last escape turned to
        self.escapes = 0
        self.pose = np.zeros(3)  # odometry (x, y, yaw) from the episode's start
        self.goal: np.ndarray | None = None  # the fused goal position in the odometry frame
        self.weight = 0.0
        self.last_action: int | None = None

    def _dead_reckon(self, collided: bool) -> None:
        """Move the odometry pose by the last action (a blocked step does not move: the env does not slide)."""
        if self.last_action == MOVE_FORWARD and not collided:
            self.pose[:2] += self.cfg.forward_step * np.array([math.cos(self.pose[2]), math.sin(self.pose[2])])
        elif self.last_action in (TURN_LEFT, TURN_RIGHT):
            turn = math.radians(self.cfg.turn_degrees)
            self.pose[2] += turn if self.last_action == TURN_LEFT else -turn

    def _fuse(self, bearing: float, distance: float) -> tuple[float, float]:
        """The goal's bearing and distance from the fused estimate (just this one without memory). It steers;
        the stop is decided on each step's own distance, since a fused point can sit where no goal is."""
        if self.cfg.memory <= 0:
            return bearing, distance
        x, y, yaw = self.pose
        seen = np.array([x + distance * math.cos(yaw + bearing), y + distance * math.sin(yaw + bearing)])
        kept = self.cfg.memory * self.weight
        self.goal = seen if self.goal is None else (kept * self.goal + seen) / (kept + 1.0)
        self.weight = kept + 1.0
        dx, dy = self.goal - self.pose[:2]
        return wrap_angle(math.atan2(dy, dx) - yaw), math.hypot(dx, dy)

    def act(self, bearing: float, distance: float, collided: bool) -> int:
        """The next action from the goal's estimated bearing (radians, CCW) and distance, and whether the last
        step was blocked."""
        action = self._act(bearing, distance, collided)
        self.last_action = action
        return action

    def _act(self, bearing: float, distance: float, collided: bool) -> int:
        cfg = self.cfg
        self.steps += 1
        self._dead_reckon(collided)
        self.near = self.near + 1 if distance < cfg.stop_distance else 0  # on this step's view: stopping is local
        bearing, _ = self._fuse(bearing, distance)
        if self.near >= cfg.stop_patience and self.steps > cfg.min_steps:
            self.plan = []
            return STOP
        if collided:
            self.plan = self._escape(bearing)
        if self.plan:
            return self.plan.pop(0)
        if abs(bearing) > math.radians(cfg.turn_threshold_deg):
            return TURN_LEFT if bearing > 0 else TURN_RIGHT
        return MOVE_FORWARD

    def _escape(self, bearing: float) -> list[int]:
        side = 1 if bearing >= 0 else -1
        if self.escapes and side == self.last_side:
            side = -side if self.escapes % 2 else side  # alternate when walls block the same side twice
        self.escapes += 1
        self.last_side = side
        turn = TURN_LEFT if side > 0 else TURN_RIGHT
        return [turn] * self.cfg.escape_turns + [MOVE_FORWARD] * self.cfg.escape_steps


def _collided(infos: list[dict[str, Any]], n: int) -> list[bool]:
    return [bool(infos[i].get("collided", False)) if i < len(infos) else False for i in range(n)]


class TruePosePolicy:
    """The controller on the true goal bearing and distance from ``info`` (privileged; the ceiling)."""

    name = "pose-controller"
    version = 0

    def __init__(self, num_envs: int, cfg: ControllerConfig | None = None):
        self.controllers = [PoseController(cfg or ControllerConfig()) for _ in range(num_envs)]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.controllers[env_index].reset()

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        n = len(self.controllers)
        hit = _collided(infos, n)
        actions = np.array(
            [c.act(float(infos[i]["goal_bearing"]), float(infos[i]["goal_distance"]), hit[i])
             for i, c in enumerate(self.controllers)]
        )  # fmt: skip
        return PolicyOutput(actions, np.zeros(n, np.float32), np.zeros(n, np.float32))


class RelPosePolicy:
    """The controller on the relative-pose network's estimate of where the goal panorama was taken."""

    def __init__(self, net: RelPoseNet, ckpt, path: Path, num_envs: int, deterministic: bool = True):
        self.net = net.eval()
        self.name = str(path)
        self.version = ckpt.version
        self.cfg = ControllerConfig(**ckpt.meta.get("config", {}).get("controller", {}))
        self.controllers = [PoseController(self.cfg) for _ in range(num_envs)]
        self.goal: torch.Tensor | None = None
        self.needs_goal = np.ones(num_envs, bool)

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.controllers[env_index].reset()
        self.needs_goal[env_index] = True

    @torch.no_grad()
    def estimate(self, obs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """(bearing radians, distance metres) of each sub-env's goal; the goal encoded once per episode."""
        current = self.net.encode(torch.from_numpy(to_strip(np.asarray(obs["rgb"]))))
        if self.goal is None or self.goal.shape != current.shape:
            self.goal, self.needs_goal[:] = torch.zeros_like(current), True
        todo = np.flatnonzero(self.needs_goal)
        if todo.size:
            self.goal[todo] = self.net.encode(torch.from_numpy(to_strip(np.asarray(obs["goal"])[todo])))
            self.needs_goal[todo] = False
        logits = self.net.pair_logits(current, self.goal)
        bearing = column_to_angle(circular_peak(logits.bearing).numpy(), self.net.columns)
        return bearing, expected_distance(logits.distance, self.net.max_distance).numpy()

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        n = len(self.controllers)
        bearing, distance = self.estimate(obs)
        hit = _collided(infos, n)
        actions = np.array(
            [c.act(float(bearing[i]), float(distance[i]), hit[i]) for i, c in enumerate(self.controllers)]
        )
        return PolicyOutput(actions, np.zeros(n, np.float32), np.zeros(n, np.float32))
