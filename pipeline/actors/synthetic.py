"""A render-free stand-in for ImageNav: the same spaces, actions and ``info`` keys, frames made with numpy.

It exists so the store, the actors and the CLI can be tested and benchmarked in seconds (a real ImageNav
panorama costs ~8 ms of CPU rendering, docs/ARCHITECTURE.md section 6). The agent moves on an open 10 m plane; the
"geodesic" distance is the straight-line one. Frames are cheap but change every step and differ per episode,
so round-trip tests compare real content. Everything is a function of the reset seed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium
import numpy as np

from pipeline.config import ConfigError
from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.store.schema import IMAGENAV_LAYOUT, register_layout

SYNTHETIC_ID = "navpipe/SyntheticImageNav-v0"
LAYOUT = dataclasses.replace(IMAGENAV_LAYOUT, env_id=SYNTHETIC_ID)  # stored as ImageNav is: same spaces and info
STEP_M, TURN_RAD, SUCCESS_M = 0.25, math.radians(10), 1.0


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


DIFFICULTY_RANGES = {"easy": (1.5, 3.0), "medium": (3.0, 5.0), "hard": (5.0, 10.0)}


class SyntheticImageNavEnv(gymnasium.Env):
    """ImageNav's interface without MuJoCo: Dict(rgb, goal) panoramas, Discrete(4) actions."""

    metadata = {"render_modes": []}

    def __init__(self, config: SyntheticConfig | dict[str, Any] | None = None) -> None:
        if isinstance(config, dict):
            config = SyntheticConfig(**config)
        self.config = config or SyntheticConfig()
        r = self.config.resolution
        pano = gymnasium.spaces.Box(0, 255, (4, r, r, 3), np.uint8)
        self.observation_space = gymnasium.spaces.Dict({"rgb": pano, "goal": pano})
        self.action_space = gymnasium.spaces.Discrete(4)

    def _view(self, pose: np.ndarray) -> np.ndarray:
        """A panorama that depends on the pose: a per-episode texture shifted by position and heading."""
        r = self.config.resolution
        shift = int(pose[0] * 8) % r, int(pose[1] * 8) % r
        turn = int(round(pose[2] / TURN_RAD)) % 36
        pano = np.roll(self._texture, shift, axis=(1, 2))
        return (pano + np.uint8(turn * 7)).astype(np.uint8)

    def _info(self) -> dict[str, Any]:
        d = float(np.linalg.norm(self._pose[:2] - self._goal[:2]))
        spl = 0.0
        if self._success:
            spl = self._start_d / max(self._path, self._start_d)
        # Imported here: the oracle module loads ImageNav's geodesic grids (~1 s), and pipeline.actors.envs, which
        # takes this env's id from this module, stays cheap to import.
        from pipeline.envs.imagenav.oracle import goal_in_agent_frame

        goal_distance, goal_bearing = goal_in_agent_frame(self._pose, self._goal)
        return {
            "geodesic_distance": d,
            "oracle_action": oracle_action(self._pose, self._goal),
            "goal_distance": goal_distance,
            "goal_bearing": goal_bearing,
            "success": self._success,
            "spl": spl,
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
            self._difficulty = str(rng.choice(list(DIFFICULTY_RANGES)))
        lo, hi = DIFFICULTY_RANGES[self._difficulty]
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
        before = float(np.linalg.norm(self._pose[:2] - self._goal[:2]))
        if action == MOVE_FORWARD:
            self._pose[:2] += STEP_M * np.array([math.cos(self._pose[2]), math.sin(self._pose[2])])
            self._path += STEP_M
        elif action in (TURN_LEFT, TURN_RIGHT):
            turn = TURN_RAD if action == TURN_LEFT else -TURN_RAD
            self._pose[2] = wrap_angle(self._pose[2] + turn)
        self._steps += 1
        info_d = float(np.linalg.norm(self._pose[:2] - self._goal[:2]))
        terminated = action == STOP
        self._success = terminated and info_d <= SUCCESS_M
        truncated = not terminated and self._steps >= self.config.max_steps
        reward = 2.5 * self._success - 0.01
        if self.config.reward == "dense":
            reward -= info_d - before
        obs = {"rgb": self._view(self._pose), "goal": self._goal_view.copy()}
        return obs, float(reward), terminated, truncated, self._info()


class SyntheticOracle:
    """Turn toward the goal, walk, STOP inside the success radius: ImageNav's oracle, on the open plane."""

    def __init__(self, env: SyntheticImageNavEnv) -> None:
        self.env = env

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        return oracle_action(info["pose"], info["goal_pose"])


def oracle_action(pose, goal) -> int:
    """The synthetic oracle's action from ``pose`` (also stored as ``info["oracle_action"]``, as ImageNav does)."""
    pose, goal = np.asarray(pose), np.asarray(goal)
    delta = goal[:2] - pose[:2]
    if np.linalg.norm(delta) <= SUCCESS_M * 0.9:
        return STOP
    err = wrap_angle(math.atan2(delta[1], delta[0]) - pose[2])
    if abs(err) <= TURN_RAD / 2:
        return MOVE_FORWARD
    return TURN_LEFT if err > 0 else TURN_RIGHT


def register() -> None:
    """Register the env with Gymnasium and its layout with the store (both once)."""
    if SYNTHETIC_ID not in gymnasium.envs.registry:
        gymnasium.register(SYNTHETIC_ID, entry_point="pipeline.actors.synthetic:SyntheticImageNavEnv")
    register_layout(LAYOUT)


register()
