"""A render-free stand-in for ImageNav: the same spaces, actions and ``info`` keys, frames made with numpy.

It exists so the store, the actors and the CLI can be tested and benchmarked in seconds (a real ImageNav
panorama costs ~8 ms of CPU rendering, docs/ARCHITECTURE.md section 6). The agent moves on an open 10 m plane
(no walls, so nothing collides and the "geodesic" distance is the straight-line one); everything else is
ImageNav's rules (:mod:`pipeline.envs.imagenav.rules`): the step and turn, the end of an episode and success,
the reward, SPL and the goal's distance and bearing. Frames are cheap but change every step and differ per
episode, so round-trip tests compare real content. Everything is a function of the reset seed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
import numpy as np

from pipeline.config import ConfigError
from pipeline.envs import SYNTHETIC_ID
from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav import rules
from pipeline.envs.imagenav.actions import MOVE_FORWARD, NUM_ACTIONS, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.episodes import DIFFICULTIES


@dataclass
class SyntheticConfig:
    """Knobs of the stand-in env (names as in ImageNavConfig where they overlap)."""

    resolution: int = 16
    max_steps: int = 60
    split: Literal["train", "test"] = "train"
    difficulty: Literal["easy", "medium", "hard", "any"] = "any"
    reward: Literal["dense", "sparse"] = "dense"
    step_seconds: float = 0.0  # sleep per step: stands in for render time (tests that must catch an actor mid-shard)

    def __post_init__(self) -> None:
        if self.resolution < 4:
            raise ConfigError(f"resolution={self.resolution} must be >= 4")
        if self.max_steps < 1:
            raise ConfigError(f"max_steps={self.max_steps} must be >= 1")

    def rules(self) -> ImageNavConfig:
        """The ImageNav config whose rules this env plays by: ImageNav's defaults (step, turn, success radius,
        reward constants) with this env's episode length and reward (its views are not ImageNav's to render)."""
        return ImageNavConfig(max_steps=self.max_steps, reward=self.reward, split=self.split,
                              difficulty=self.difficulty)  # fmt: skip


class SyntheticImageNavEnv(gymnasium.Env):
    """ImageNav's interface without MuJoCo: Dict(rgb, goal) panoramas, Discrete(4) actions."""

    metadata = {"render_modes": []}

    def __init__(self, config: SyntheticConfig | dict[str, Any] | None = None) -> None:
        if isinstance(config, dict):
            config = SyntheticConfig(**config)
        self.config = config or SyntheticConfig()
        self.rules = self.config.rules()
        r = self.config.resolution
        pano = gymnasium.spaces.Box(0, 255, (4, r, r, 3), np.uint8)
        self.observation_space = gymnasium.spaces.Dict({"rgb": pano, "goal": pano})
        self.action_space = gymnasium.spaces.Discrete(NUM_ACTIONS)

    def _view(self, pose: np.ndarray) -> np.ndarray:
        """A panorama that depends on the pose: a per-episode texture shifted by position and heading."""
        r = self.config.resolution
        shift = int(pose[0] * 8) % r, int(pose[1] * 8) % r
        turn = int(round(pose[2] / math.radians(self.rules.turn_degrees))) % 36
        pano = np.roll(self._texture, shift, axis=(1, 2))
        return (pano + np.uint8(turn * 7)).astype(np.uint8)

    def _distance(self) -> float:
        """The straight-line distance to the goal: the plane's geodesic one."""
        return float(rules.goal_in_agent_frame(self._pose[None], self._goal[None])[0][0])

    def _info(self) -> dict[str, Any]:
        distance, bearing = rules.goal_in_agent_frame(self._pose[None], self._goal[None])
        spl = rules.spl(np.array([self._success]), np.array([self._start_d]), np.array([self._path]))
        return {
            "geodesic_distance": float(distance[0]),
            "oracle_action": oracle_action(self._pose, self._goal, self.rules),
            "goal_distance": float(distance[0]),
            "goal_bearing": float(bearing[0]),
            "success": self._success,
            "spl": float(spl[0]),
            "path_length": self._path,
            "collided": False,
            "room_type": np.array([(self._scene + i) % 5 for i in range(4)], dtype=np.int64),
            "pose": self._pose.copy(),
            "scene_id": self._scene,
            "split": self.config.split,
            "difficulty": self._difficulty,
            "episode_id": f"{self.config.split}-{self._scene}-{self._seed}",
            "start_pose": self._start.copy(),
            "goal_pose": self._goal.copy(),
            "geodesic_start_distance": self._start_d,
            "episode_seed": self._seed,
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        r = self.config.resolution
        self._seed = int(seed) if seed is not None else int(rng.integers(2**31))
        self._scene = int(rng.integers(100))
        self._difficulty = self.config.difficulty
        if self._difficulty == "any":
            self._difficulty = str(rng.choice(list(DIFFICULTIES)))
        lo, hi = DIFFICULTIES[self._difficulty]
        self._texture = rng.integers(0, 256, (4, r, r, 3), dtype=np.uint8)
        self._start = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        angle, dist = rng.uniform(-math.pi, math.pi), rng.uniform(lo, hi)
        self._goal = np.array([dist * math.cos(angle), dist * math.sin(angle), 0.0])
        self._pose, self._path, self._success, self._steps = self._start.copy(), 0.0, False, 0
        self._start_d = float(dist)
        self._goal_view = self._view(self._goal)
        return {"rgb": self._view(self._pose), "goal": self._goal_view.copy()}, self._info()

    def step(self, action):
        if self.config.step_seconds > 0:
            time.sleep(self.config.step_seconds)
        action = int(action)
        before = self._distance()
        if action == MOVE_FORWARD:  # the open plane: nothing blocks a step
            self._pose[:2] += self.rules.forward_step * np.array([math.cos(self._pose[2]), math.sin(self._pose[2])])
            self._path += self.rules.forward_step
        elif action in (TURN_LEFT, TURN_RIGHT):
            turn = math.radians(self.rules.turn_degrees) * (1 if action == TURN_LEFT else -1)
            self._pose[2] = wrap_angle(self._pose[2] + turn)
        self._steps += 1
        after = self._distance()
        end = rules.outcome(np.array([action]), np.array([after]), np.array([self._steps]), self.rules)
        terminated, truncated = bool(end.terminated[0]), bool(end.truncated[0])
        self._success = bool(end.success[0])
        reward = float(rules.rewards(self.rules, end.success, np.array([before]), np.array([after]))[0])
        obs = {"rgb": self._view(self._pose), "goal": self._goal_view.copy()}
        return obs, reward, terminated, truncated, self._info()


class SyntheticOracle:
    """Turn toward the goal, walk, STOP inside the success radius: ImageNav's oracle, on the open plane."""

    def __init__(self, env: SyntheticImageNavEnv) -> None:
        self.env = env

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        return oracle_action(info["pose"], info["goal_pose"], self.env.unwrapped.rules)


def oracle_action(pose, goal, cfg: ImageNavConfig) -> int:
    """The plane's oracle action from ``pose`` (also stored as ``info["oracle_action"]``, as ImageNav does):
    with no walls, the geodesic follower turns toward the goal and walks straight, and stops a little inside
    the success radius."""
    distance, bearing = rules.goal_in_agent_frame(np.asarray(pose, np.float64)[None], np.asarray(goal)[None])
    if distance[0] <= cfg.success_distance * 0.9:
        return STOP
    if abs(bearing[0]) <= math.radians(cfg.turn_degrees) / 2:
        return MOVE_FORWARD
    return TURN_LEFT if bearing[0] > 0 else TURN_RIGHT


def register() -> None:
    """Register the env with Gymnasium (once)."""
    if SYNTHETIC_ID not in gymnasium.envs.registry:
        gymnasium.register(SYNTHETIC_ID, entry_point="pipeline.envs.synthetic:SyntheticImageNavEnv")


register()
