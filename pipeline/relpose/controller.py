"""ImageNav by relative pose: a controller that turns toward where the goal lies, walks, gets around walls and
stops when the goal is near; as a policy the actors play (``navpipe eval/collect --policy <relpose checkpoint>``).

The controller (:class:`PoseController`) acts on an estimate of the goal's bearing and distance, whoever makes
it: :class:`RelPosePolicy` takes it from the relative-pose network (the goal panorama encoded once per episode,
the current panorama every step); :class:`TruePosePolicy` reads the true one from ``info`` (privileged: the
ceiling a perfect estimate would reach, never a deployable agent).

Memory (``memory`` > 0): the controller steers by the goal fused over the episode in the frame of its own
dead reckoning (:class:`pipeline.relpose.memory.GoalMemory`), and stops on each step's own distance estimate.

Getting around walls: a blocked step starts an escape, which turns away by ``escape_turns`` turns (toward the
goal's side first, and away from the side the previous escape took after a second collision) and then walks up to
``escape_steps`` steps before it looks at the estimate again.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pipeline.config import from_dict
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.models.relpose import RelPoseNet
from pipeline.policy import PolicyOutput
from pipeline.relpose.memory import GoalMemory, Motion
from pipeline.relpose.readout import GoalReader


@dataclass(frozen=True)
class ControllerConfig:
    """The controller's thresholds; tuned on training scenes only. Its turn and step are the env's (:class:`Motion`,
    given by the actors through ``bind_env``); stored configs from when it copied them hold the env's defaults."""

    FORMER_FIELDS: ClassVar[dict[str, tuple[float, str]]] = {
        "turn_degrees": (10.0, "the env's turn_degrees"), "forward_step": (0.25, "the env's forward_step"),
    }  # fmt: skip

    turn_threshold_deg: float = 15.0  # turn toward the goal when it is further off the heading than this
    stop_distance: float = 0.6  # STOP when the estimated distance is below this (success radius: 1.0 m)
    stop_patience: int = 1  # consecutive steps under stop_distance before STOP
    escape_turns: int = 9  # turns (of the env's turn_degrees) away from a wall after a blocked step
    escape_steps: int = 4  # forward steps of an escape before the estimate steers again
    min_steps: int = 0  # never STOP before this many steps
    memory: float = 0.9  # 0: act on each step's estimate alone; else the weight kept of the fused goal per step


class PoseController:
    """One sub-env's controller state: the escape in progress, and how long the goal has looked near."""

    def __init__(self, cfg: ControllerConfig, motion: Motion | None = None):
        self.cfg, self.motion = cfg, motion or Motion()
        self.reset()

    def reset(self) -> None:
        self.plan: list[int] = []  # actions of the escape in progress
        self.near = 0
        self.steps = 0
        self.last_side = 0  # +1 left, -1 right: the side the last escape turned to
        self.escapes = 0
        self.memory = GoalMemory(self.cfg.memory, self.motion)
        self.last_action: int | None = None

    def act(self, bearing: float, distance: float, collided: bool) -> int:
        """The next action from the goal's estimated bearing (radians, CCW) and distance, and whether the last
        step was blocked."""
        action = self._act(bearing, distance, collided)
        self.last_action = action
        return action

    def _act(self, bearing: float, distance: float, collided: bool) -> int:
        cfg = self.cfg
        self.steps += 1
        bearing, _ = self.memory.step(self.last_action, collided, bearing, distance)  # steer by the fused goal
        self.near = self.near + 1 if distance < cfg.stop_distance else 0  # on this step's view: stopping is local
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


def bind_controllers(cfg: ControllerConfig, env_config: dict[str, Any], n: int, who: str) -> list[PoseController]:
    """``n`` fresh controllers that dead-reckon with the env's motion; an env they cannot dead-reckon is refused."""
    motion = Motion.for_memory(env_config, cfg.memory, f"the controller of {who}")
    return [PoseController(cfg, motion) for _ in range(n)]


def blocked_steps(infos: list[dict[str, Any]], n: int) -> list[bool]:
    return [bool(infos[i].get("collided", False)) if i < len(infos) else False for i in range(n)]


class ControllerPolicy:
    """What both controller policies share: one :class:`PoseController` per sub-env, bound to the env played,
    steered by a bearing and distance per sub-env."""

    name: str

    def __init__(self, cfg: ControllerConfig, num_envs: int):
        self.cfg = cfg
        self.controllers = [PoseController(cfg) for _ in range(num_envs)]

    def bind_env(self, env_config: dict[str, Any]) -> None:
        """Dead-reckon with the motion of the env played (the actors call this before the first episode)."""
        self.controllers = bind_controllers(self.cfg, env_config, len(self.controllers), self.name)

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.controllers[env_index].reset()

    def steer(self, bearing: Sequence[float], distance: Sequence[float], infos: list[dict[str, Any]]) -> PolicyOutput:
        """Each sub-env's controller's action on its goal bearing and distance and whether its last step was
        blocked."""
        n = len(self.controllers)
        hit = blocked_steps(infos, n)
        actions = np.array(
            [c.act(float(bearing[i]), float(distance[i]), hit[i]) for i, c in enumerate(self.controllers)]
        )
        return PolicyOutput(actions, np.zeros(n, np.float32), np.zeros(n, np.float32))


class TruePosePolicy(ControllerPolicy):
    """The controller on the true goal bearing and distance from ``info`` (privileged; the ceiling)."""

    name = "pose-controller"
    version = 0

    def __init__(self, num_envs: int, cfg: ControllerConfig | None = None):
        super().__init__(cfg or ControllerConfig(), num_envs)

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        return self.steer([i["goal_bearing"] for i in infos], [i["goal_distance"] for i in infos], infos)


class RelPosePolicy(ControllerPolicy):
    """The controller on the relative-pose network's estimate of where the goal panorama was taken."""

    def __init__(self, net: RelPoseNet, ckpt, path: Path, num_envs: int, deterministic: bool = True):
        self.net = net.eval()
        self.name = str(path)
        self.version = ckpt.version
        cfg = from_dict(ControllerConfig, ckpt.meta.get("config", {}).get("controller", {}), prefix="controller.")
        super().__init__(cfg, num_envs)
        self.reader = GoalReader(net, num_envs)

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        super().reset(env_index, seed, augmentation_seed)
        self.reader.reset(env_index)

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        estimate = self.reader.read(obs)[1]
        return self.steer(estimate.bearing, estimate.distance, infos)
