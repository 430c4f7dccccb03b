"""IceMaze: a velocity-commanded quadruped that must find out that a clear-looking hallway is icy (seed task 2).

One ``step`` holds the command [vx, vy, yaw_rate] for ``control_dt`` (0.75 s, the seed's timestep) while the
trot gait walks the robot, then reads the seed's sensors: a front RGB image and depth image, a 100x100 occupancy
grid from a simulated LiDAR, the x and y distance to the goal, and the IMU. Episodes end at the goal, or when
the robot has not moved for 20 consecutive steps (seed: "falls over, velocity too low, or stuck at a wall").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np

from pipeline.config import ConfigError, from_dict, to_dict
from pipeline.envs.angles import wrap_angle
from pipeline.envs.icemaze import maze, robot
from pipeline.envs.icemaze.command_filter import CommandFilter
from pipeline.envs.icemaze.rewards import REWARDS, seed_rewards

RewardName = Literal["sparse", "progress", "min_distance"]
CommandFilterName = Literal["on", "off"]
GAIT_RATE = 100.0  # Hz at which the trot gait updates the servo targets
START_YAW_JITTER = 0.25  # rad; the start heading varies this much around "facing down the maze"
OCCUPIED, UNKNOWN, FREE = 255, 128, 0  # occupancy cell values: 255 * probability of being occupied
OBSTACLE_Z = (0.10, 2.0)  # LiDAR returns between these heights (m) are obstacles; a 2.6 cm ramp is not
# IMU saturation like a typical MEMS IMU (+-16 g, +-2000 deg/s); heading in [-pi, pi].
# Command filter defaults, chosen with experiments/icemaze_command_noise.py: see docs/BENCHMARKS.md.
COMMAND_TIME_CONSTANT = 0.2
COMMAND_RATE_LIMIT = (1.0, 1.0, 2.0)
# The gait's drift correction compares command and odometry over this many control steps: 2 x 0.75 s = 5 trot
# periods, whole strides, so the within-stride sway (0.75 s is 2.5 strides) does not alias into the estimate.
CORRECTION_WINDOW = 2
IMU_LIMIT = np.array([16 * 9.81] * 3 + [math.radians(2000)] * 3 + [math.pi], dtype=np.float32)


@dataclass
class IceMazeConfig:
    """Everything an IceMaze episode depends on; numbers cite the seed where they come from it."""

    rgb_height: int = 60  # seed: 480x640 RealSense RGB; 1/8 of that by default
    rgb_width: int = 80
    depth_height: int = 45  # seed: 720x1280 RealSense depth; 1/16 of that by default
    depth_width: int = 80
    depth_max: float = 10.0  # m; the D435's range, farther (or sky) reads as this
    occupancy_size: int = 100  # seed: 100x100 occupancy grid
    occupancy_resolution: float = 0.1  # m per cell, so the grid covers 10 m x 10 m around the robot
    lidar_channels: int = 16  # seed: VLP-16, 16 channels over +-15 degrees
    lidar_azimuths: int = 180  # rays per channel around the robot (2 degrees apart)
    control_dt: float = 0.75  # seed: "at each timestep (0.75 simulated seconds)"
    timestep: float = 0.005  # physics step; control_dt must be a whole number of these
    max_steps: int = 250  # seed: "each trajectory comprises 250 steps"; truncated after this many
    goal_radius: float = 0.5  # m; reaching within this of the goal ends the episode
    stuck_steps: int = 20  # seed: terminal when the robot "has not moved for 20 consecutive steps"
    move_threshold: float = 0.05  # m; a step that moves the body less than this is "stationary" (info["moved"])
    stuck_radius: float = 0.5  # m; never leaving a circle this big for stuck_steps steps counts as not moving
    reward: RewardName = "min_distance"  # seed rewards 1, 2, 3: "sparse", "progress", "min_distance"
    ice_friction: float = 0.05  # seed: "icy friction (mu = 0.05)"
    ground_friction: float = 1.0  # floor and dry ramp
    swap_probability: float = 0.5  # seed: "ramp positions randomly swap with 50% probability" each episode
    start_jitter: float = 0.2  # m; the start position varies uniformly this much in x and y
    # None: the seed's start (top middle). (a, b): a reverse curriculum: start on a random hallway's
    # route to the goal, where the route length still ahead is a uniform fraction in [a, b] of the whole route
    # ((0, 0.3): near the goal; (0, 1): anywhere along the way, above an icy ramp too), facing along the route.
    start_from_goal: tuple[float, float] | None = None
    # False: neither ramp is icy (the dry maze a curriculum can begin with); info["icy_hallway"] still names the
    # layout drawn, and info["on_ice"] is always False.
    ice: bool = True
    render_height: int = 320  # render(): the maze from above
    render_width: int = 240
    # False: ``rgb`` and ``depth`` are all zeros and never rendered, for policies that do not look (same spaces).
    render_images: bool = True
    # The gait's command filter: "off" hands the policy's command straight to the gait (ablation).
    command_filter: CommandFilterName = "on"
    command_time_constant: float = COMMAND_TIME_CONSTANT  # s, first-order low-pass; 0 for a pure rate limit
    command_rate_limit: tuple[float, float, float] = COMMAND_RATE_LIMIT  # per second: m/s^2, m/s^2, rad/s^2
    level_feedback: bool = True  # trunk-level feedback in the gait; False for the open-loop trot

    def __post_init__(self) -> None:
        for name in (
            "rgb_height",
            "rgb_width",
            "depth_height",
            "depth_width",
            "occupancy_size",
            "lidar_channels",
            "lidar_azimuths",
            "max_steps",
            "stuck_steps",
            "render_height",
            "render_width",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"icemaze.{name}={value!r} must be a whole number >= 1")
        for name in (
            "rgb_height",
            "rgb_width",
            "depth_height",
            "depth_width",
            "render_height",
            "render_width",
        ):
            if getattr(self, name) > 4096:
                raise ConfigError(f"icemaze.{name}={getattr(self, name)} is too large; use at most 4096 pixels")
        for name in (
            "depth_max",
            "occupancy_resolution",
            "control_dt",
            "timestep",
            "goal_radius",
            "ice_friction",
        ):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not value > 0 or not math.isfinite(value):
                raise ConfigError(f"icemaze.{name}={value!r} must be a positive number")
        for name in ("move_threshold", "ground_friction", "start_jitter", "command_time_constant"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not value >= 0 or not math.isfinite(value):
                raise ConfigError(f"icemaze.{name}={value!r} must be a number >= 0")
        if len(self.command_rate_limit) != 3 or not all(
            isinstance(v, int | float) and v > 0 and math.isfinite(v) for v in self.command_rate_limit
        ):
            raise ConfigError(
                f"icemaze.command_rate_limit={self.command_rate_limit!r} must be three positive numbers "
                "(vx, vy in m/s^2, yaw_rate in rad/s^2); set command_filter='off' for no filter"
            )
        substeps = self.control_dt / self.timestep
        if abs(substeps - round(substeps)) > 1e-6:
            raise ConfigError(
                f"icemaze.control_dt={self.control_dt} is not a whole number of timestep={self.timestep} "
                f"physics steps ({substeps:.3f}); pick values so that control_dt / timestep is an integer"
            )
        if self.timestep > 0.01:
            raise ConfigError(f"icemaze.timestep={self.timestep} is too coarse for the gait; use <= 0.01 s")
        if not 0.0 <= self.swap_probability <= 1.0:
            raise ConfigError(f"icemaze.swap_probability={self.swap_probability!r} must lie in [0, 1]")
        if self.reward not in REWARDS:
            raise ConfigError(f"icemaze.reward={self.reward!r} is not one of {sorted(REWARDS)}; pick one of those")
        if self.start_from_goal is not None and not (
            len(self.start_from_goal) == 2 and 0.0 <= self.start_from_goal[0] <= self.start_from_goal[1] <= 1.0
        ):
            raise ConfigError(
                f"icemaze.start_from_goal={self.start_from_goal!r} must be [a, b] with 0 <= a <= b <= 1 "
                "(fractions of the route still ahead), or null for the seed's start"
            )
        if self.ice_friction >= self.ground_friction:
            raise ConfigError(
                f"icemaze.ice_friction={self.ice_friction} must be below ground_friction={self.ground_friction}, "
                "or the icy ramp is not icy"
            )

    @property
    def substeps(self) -> int:
        return round(self.control_dt / self.timestep)

    @property
    def gait_ticks(self) -> np.ndarray:
        """Physics steps per gait tick over one control step: the gait updates the servos at GAIT_RATE."""
        every = max(1, round(1.0 / (GAIT_RATE * self.timestep)))
        ticks = [every] * (self.substeps // every)
        if self.substeps % every:
            ticks.append(self.substeps % every)
        return np.array(ticks)


def resolve_config(config: IceMazeConfig | dict[str, Any] | None, overrides: dict[str, Any]) -> IceMazeConfig:
    """One config from a dataclass, a dict or nothing, with keyword overrides on top; unknown keys are errors."""
    if config is None:
        data: dict[str, Any] = {}
    elif isinstance(config, IceMazeConfig):
        data = to_dict(config)
    elif isinstance(config, dict):
        data = dict(config)
    else:
        raise ConfigError(f"IceMaze config must be an IceMazeConfig, a dict or None, got {type(config).__name__}")
    data.update(overrides)
    return from_dict(IceMazeConfig, data)


def yaw_of(quat: np.ndarray) -> float:
    """Heading (rad) of a MuJoCo quaternion (w, x, y, z)."""
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def lidar_directions(channels: int, azimuths: int) -> np.ndarray:
    """Unit ray directions in the sensor frame, (channels * azimuths, 3), channel-major, VLP-16 elevations."""
    elevation = np.radians(np.linspace(-15.0, 15.0, channels)) if channels > 1 else np.zeros(1)
    azimuth = np.arange(azimuths) * (2 * np.pi / azimuths)
    el, az = np.meshgrid(elevation, azimuth, indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)


class IceMazeEnv(gym.Env):
    """The seed's simple maze with one icy ramp; see the module docstring and ``IceMazeConfig``.

    Action: [vx, vy, yaw_rate] in the robot frame, limited to ``robot.COMMAND_LOW``..``COMMAND_HIGH``
    (vx +-0.6 m/s, vy +-0.3 m/s, yaw_rate +-1 rad/s); values outside are clipped. The gait gets it through
    the command filter (``command_filter``: a rate-limited low-pass, see ``command_filter.py``), as a real
    quadruped controller would, and keeps the trunk level with roll and pitch feedback (``level_feedback``).

    Observation (a Dict):
      - ``rgb``: uint8 (rgb_height, rgb_width, 3) from the front camera (42 degree vertical field of view).
      - ``depth``: float32 (depth_height, depth_width), metres along the view axis, capped at ``depth_max``.
        With ``render_images=False`` both are zeros and nothing is rendered; the keys and spaces stay, so the
        store's schema and the agent's inputs are the same either way.
      - ``occupancy``: uint8 (N, N) grid centred on the robot and turned with it (row 0 is ahead, column 0 is to
        the left), 0 free, 128 unknown, 255 occupied, from the LiDAR's returns between 0.1 m and 2 m high.
      - ``goal_delta``: float32 (2,), goal minus robot position, world x and y (the seed's goal heuristic).
      - ``imu``: float32 (7,), linear acceleration (3, m/s^2) and angular velocity (3, rad/s) in the body
        frame, saturating at +-16 g and +-2000 deg/s, then the heading (world yaw, rad).

    Layout: at each reset the icy hallway swaps with ``swap_probability`` (the seed's 0.5) from the previous
    episode's; a reset with a seed starts from the base layout (right hallway icy) before that draw, so the same
    seed always gives the same layout. ``info["icy_hallway"]`` says which one it is.

    ``reset(options=...)`` accepts ``icy_hallway`` ("left" or "right") to force the layout and ``start_pose``
    (x, y, yaw) to place the robot; the random draws happen either way, so the stream stays the same.

    Rendering uses EGL. A process that has rendered must not fork new envs (Mesa deadlocks in the child):
    give ``AsyncVectorEnv`` ``context="forkserver"`` or ``"spawn"`` unless the parent never rendered.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # a step is 0.75 s: videos play 3x real time

    def __init__(
        self,
        config: IceMazeConfig | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        self.config = resolve_config(config, overrides)
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode={render_mode!r} is not supported; use None or 'rgb_array'")
        self.render_mode = render_mode
        self.layout = maze.MazeLayout()
        cfg = self.config
        offscreen = (
            max(cfg.rgb_width, cfg.depth_width, cfg.render_width),
            max(cfg.rgb_height, cfg.depth_height, cfg.render_height),
        )
        xml = maze.maze_mjcf(self.layout, cfg.timestep, cfg.ground_friction, offscreen)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.gait = robot.TrotGait()
        self.command_filter = CommandFilter(
            cfg.command_time_constant, np.array(cfg.command_rate_limit), enabled=cfg.command_filter == "on"
        )
        self._tick_steps = cfg.gait_ticks
        self._level = cfg.level_feedback
        self._tick_dts = self._tick_steps * cfg.timestep
        self._trunk = self.model.body("robot").id
        self._ramp_geoms = {
            h: np.array([self.model.geom(n).id for n in maze.ramp_geom_names(h)]) for h in maze.HALLWAYS
        }
        self._foot_geoms = np.array([self.model.geom(f"{leg}_foot").id for leg in robot.LEGS])
        self._lidar_site = self.model.site("lidar").id
        self._rays = lidar_directions(cfg.lidar_channels, cfg.lidar_azimuths)
        self._renderers: dict[str, mujoco.Renderer] = {}
        self.stage_seconds = {"physics": 0.0, "rendering": 0.0, "ray_casting": 0.0}

        self.action_space = gym.spaces.Box(
            robot.COMMAND_LOW.astype(np.float32), robot.COMMAND_HIGH.astype(np.float32), dtype=np.float32
        )
        n = cfg.occupancy_size
        reach = float(max(self.layout.width, self.layout.height) + 1)
        self.observation_space = gym.spaces.Dict(
            {
                "rgb": gym.spaces.Box(0, 255, (cfg.rgb_height, cfg.rgb_width, 3), np.uint8),
                "depth": gym.spaces.Box(0.0, cfg.depth_max, (cfg.depth_height, cfg.depth_width), np.float32),
                "occupancy": gym.spaces.Box(0, 255, (n, n), np.uint8),
                "goal_delta": gym.spaces.Box(-reach, reach, (2,), np.float32),
                "imu": gym.spaces.Box(-IMU_LIMIT, IMU_LIMIT, dtype=np.float32),
            }
        )
        self.icy_hallway = "right"  # the base layout: ice on the shorter way; reset swaps it
        self._distances: list[float] = []
        self._moved: list[bool] = []
        self._positions: list[np.ndarray] = []
        self._odometry: list[tuple[np.ndarray, np.ndarray]] = []
        self._steps = 0

    # ----------------------------------------------------------------------------------------------- episode
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"icy_hallway", "start_pose"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; IceMaze accepts 'icy_hallway' and 'start_pose'")
        if seed is not None:
            self.icy_hallway = "right"  # the same seed gives the same layout, whatever ran before
        swap = self.np_random.random() < self.config.swap_probability
        jitter = self.np_random.uniform(-1.0, 1.0, size=3)
        if swap:
            self.icy_hallway = "left" if self.icy_hallway == "right" else "right"
        if "icy_hallway" in options:
            if options["icy_hallway"] not in maze.HALLWAYS:
                raise ValueError(f"icy_hallway={options['icy_hallway']!r} must be 'left' or 'right'")
            self.icy_hallway = options["icy_hallway"]
        self._set_ice(self.icy_hallway)

        sx, sy, syaw = self.layout.start
        if self.config.start_from_goal is not None:  # drawn only then: the seed's episodes stay as they were
            hallway = maze.HALLWAYS[int(self.np_random.integers(2))]
            sx, sy, syaw = maze.point_on_route(
                self.layout, hallway, self.np_random.uniform(*self.config.start_from_goal)
            )
        spread = self.config.start_jitter
        start = np.array([sx + spread * jitter[0], sy + spread * jitter[1], syaw + START_YAW_JITTER * jitter[2]])
        if "start_pose" in options:
            start = np.asarray(options["start_pose"], dtype=np.float64).reshape(3)
        self._place_robot(start)

        self._distances = [self._distance_to_goal()]
        self._moved = []
        self._positions = [self.data.qpos[:2].copy()]
        self._steps = 0
        return self._observation(), self._info(moved=False, termination="")

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        command = np.clip(np.asarray(action, dtype=np.float64).reshape(3), robot.COMMAND_LOW, robot.COMMAND_HIGH)
        before = self.data.qpos[:2].copy()
        self._simulate(command)
        self._steps += 1

        moved = bool(np.linalg.norm(self.data.qpos[:2] - before) >= self.config.move_threshold)
        self._positions.append(self.data.qpos[:2].copy())
        distance = self._distance_to_goal()
        self._distances.append(distance)
        self._moved.append(moved)
        reward = float(seed_rewards(self.config.reward, self._distances, self._moved, self.config.goal_radius)[-1])

        termination = ""
        if distance <= self.config.goal_radius:
            termination = "goal"
        elif self._stuck():
            termination = "fell" if self._fell() else "stuck"
        terminated = termination != ""
        truncated = not terminated and self._steps >= self.config.max_steps
        if truncated:
            termination = "time_limit"
        return self._observation(), reward, terminated, truncated, self._info(moved, termination)

    def render(self) -> np.ndarray | None:
        """The maze from above (rgb_array), robot included; None without a render mode."""
        if self.render_mode != "rgb_array":
            return None
        renderer = self._renderer("overview", self.config.render_height, self.config.render_width, depth=False)
        renderer.update_scene(self.data, camera="overview")
        return renderer.render()

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    # ----------------------------------------------------------------------------------------------- physics
    def _set_ice(self, hallway: str) -> None:
        for name, geoms in self._ramp_geoms.items():
            icy = self.config.ice and name == hallway
            self.model.geom_friction[geoms, 0] = self.config.ice_friction if icy else self.config.ground_friction

    def _place_robot(self, pose: np.ndarray) -> None:
        """Robot standing at (x, y, yaw), settled on its feet for a quarter second before the episode starts."""
        mujoco.mj_resetData(self.model, self.data)
        x, y, yaw = pose
        self.data.qpos[:3] = [x, y, robot.STAND_HEIGHT + robot.FOOT_RADIUS + 0.005]
        self.data.qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        self.data.qpos[7:] = robot.STAND_QPOS
        self.data.ctrl[:] = robot.STAND_QPOS
        self.gait.reset()
        self.command_filter.reset()
        mujoco.mj_step(self.model, self.data, nstep=round(0.25 / self.config.timestep))
        self._odometry = [(self._pose(), np.zeros(3))]  # (pose after a control step, its mean command)

    def _mean_body_velocity(self, before: np.ndarray, after: np.ndarray, seconds: float) -> np.ndarray:
        """Body-frame [vx, vy, yaw_rate] averaged over a control step, from the poses (x, y, yaw) at its ends:
        the robot's own odometry, and free of the trot's within-stride sway that an instantaneous reading has."""
        turn = wrap_angle(after[2] - before[2])
        mid = before[2] + turn / 2
        c, s = math.cos(mid), math.sin(mid)
        dx, dy = after[0] - before[0], after[1] - before[1]
        return np.array([c * dx + s * dy, -s * dx + c * dy, turn]) / seconds

    def _correct_drift(self) -> None:
        """Feed the gait's integral correction with command and odometry over the last CORRECTION_WINDOW steps."""
        del self._odometry[: -(CORRECTION_WINDOW + 1)]
        (before, _), (after, _) = self._odometry[0], self._odometry[-1]
        steps = len(self._odometry) - 1
        commanded = np.mean([c for _, c in self._odometry[1:]], axis=0)
        self.gait.correct(commanded, self._mean_body_velocity(before, after, steps * self.config.control_dt))

    def _simulate(self, command: np.ndarray) -> None:
        """Hold ``command`` for one control step: filter it, plan every gait tick's servo targets at once (the
        gait does not depend on the robot's state within a step), then step MuJoCo tick by tick."""
        start = time.perf_counter()
        commands = self.command_filter.run(command, self._tick_dts)
        targets = self.gait.plan(commands, self._tick_dts)
        ctrl, up, gyro = self.data.ctrl, self.data.xmat[self._trunk, 6:8], self.data.qvel[3:5]
        sensitivity = self.gait.height_sensitivity
        for target, dq_dz, nstep in zip(targets, sensitivity, self._tick_steps.tolist(), strict=True):
            ctrl[:] = target + robot.level_feedback(up, gyro, dq_dz) if self._level else target
            mujoco.mj_step(self.model, self.data, nstep=nstep)
        self._odometry.append((self._pose(), self._tick_dts @ commands / self.config.control_dt))
        self._correct_drift()
        self.stage_seconds["physics"] += time.perf_counter() - start

    def _stuck(self) -> bool:
        """No motion for ``stuck_steps`` consecutive steps: the body stayed within ``stuck_radius`` of where it
        was that many steps ago. A radius rather than a per-step threshold, because a robot slipping on ice
        shuffles 5-25 cm every step without getting anywhere (measured on the icy ramp)."""
        window = self._positions[-(self.config.stuck_steps + 1) :]
        if len(window) <= self.config.stuck_steps:
            return False
        return bool(np.all(np.linalg.norm(np.array(window) - window[0], axis=1) < self.config.stuck_radius))

    def _distance_to_goal(self) -> float:
        return float(np.linalg.norm(self.data.qpos[:2] - np.asarray(self.layout.goal)))

    def _fell(self) -> bool:
        """Trunk tilted more than 60 degrees or lying on the ground."""
        up_z = self.data.xmat[self._trunk][8]
        return bool(up_z < 0.5 or self.data.qpos[2] < 0.12)

    def _on_ice(self) -> bool:
        """Whether a foot touches the icy ramp now."""
        if not self.config.ice:
            return False
        contacts = self.data.contact.geom[: self.data.ncon]
        icy = self._ramp_geoms[self.icy_hallway]
        return bool(np.any(np.isin(contacts, icy).any(axis=1) & np.isin(contacts, self._foot_geoms).any(axis=1)))

    def _pose(self) -> np.ndarray:
        return np.array([self.data.qpos[0], self.data.qpos[1], yaw_of(self.data.qpos[3:7])])

    def _info(self, moved: bool, termination: str) -> dict[str, Any]:
        return {
            "distance_to_goal": self._distances[-1],
            "on_ice": self._on_ice(),
            "moved": moved,
            "icy_hallway": self.icy_hallway,
            "fell": self._fell(),
            "termination": termination,
            "pose": self._pose(),
        }

    # ----------------------------------------------------------------------------------------------- sensors
    def _renderer(self, name: str, height: int, width: int, depth: bool) -> mujoco.Renderer:
        """One offscreen renderer per image kind, made on first use with the cheap scene flags."""
        if name not in self._renderers:
            renderer = mujoco.Renderer(self.model, height=height, width=width)
            # Measured here: shadows and reflections make CPU (llvmpipe) rendering ~15x slower.
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
            if depth:
                renderer.enable_depth_rendering()
            self._renderers[name] = renderer
        return self._renderers[name]

    def _camera_images(self) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        if not cfg.render_images:  # the spaces stay the same, so the store's schema and the agent do too
            rgb_shape, depth_shape = (cfg.rgb_height, cfg.rgb_width, 3), (cfg.depth_height, cfg.depth_width)
            return np.zeros(rgb_shape, np.uint8), np.zeros(depth_shape, np.float32)
        start = time.perf_counter()
        rgb_renderer = self._renderer("rgb", cfg.rgb_height, cfg.rgb_width, depth=False)
        rgb_renderer.update_scene(self.data, camera="rgb")
        rgb = rgb_renderer.render().copy()
        depth_renderer = self._renderer("depth", cfg.depth_height, cfg.depth_width, depth=True)
        depth_renderer.update_scene(self.data, camera="depth")
        depth = np.minimum(depth_renderer.render(), cfg.depth_max).astype(np.float32)
        self.stage_seconds["rendering"] += time.perf_counter() - start
        return rgb, depth

    def _occupancy(self) -> np.ndarray:
        """Robot-centred occupancy grid from one LiDAR sweep (seed: VLP-16 point cloud -> OctoMap -> 100x100)."""
        start = time.perf_counter()
        cfg = self.config
        n, res = cfg.occupancy_size, cfg.occupancy_resolution
        origin = self.data.site_xpos[self._lidar_site].copy()
        rays = self._rays @ self.data.site_xmat[self._lidar_site].reshape(3, 3).T
        cutoff = n * res * math.sqrt(0.5)
        dist = np.empty(len(rays))
        geom = np.empty(len(rays), dtype=np.int32)
        mujoco.mj_multiRay(
            self.model, self.data, origin, rays.reshape(-1), np.array([1, 0, 0, 0, 0, 0], np.uint8),
            1, -1, geom, dist, None, len(rays), cutoff,
        )  # fmt: skip
        hit = dist >= 0
        yaw = yaw_of(self.data.qpos[3:7])
        c, s = math.cos(yaw), math.sin(yaw)

        def cells(dx: np.ndarray, dy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            ahead, left = c * dx + s * dy, -s * dx + c * dy
            row = np.floor(n / 2 - ahead / res).astype(int)
            col = np.floor(n / 2 - left / res).astype(int)
            inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
            return row, col, inside

        grid = np.full((n, n), UNKNOWN, dtype=np.uint8)
        # Free space: along the most nearly horizontal channel, up to its hit or its full reach.
        level = int(np.argmin(np.abs(self._rays[:: cfg.lidar_azimuths, 2])))
        sweep = slice(level * cfg.lidar_azimuths, (level + 1) * cfg.lidar_azimuths)
        flat = np.hypot(rays[sweep, 0], rays[sweep, 1])
        reach = np.where(hit[sweep], dist[sweep], cutoff) * flat
        t = np.arange(0.0, cutoff, res / 2)[:, None]
        along = t < reach[None, :] - res / 2
        unit = rays[sweep, :2] / flat[:, None]
        row, col, inside = cells((t * unit[:, 0])[along], (t * unit[:, 1])[along])
        grid[row[inside], col[inside]] = FREE
        # Obstacles: every return in the obstacle height band; the floor and the low ramps are not obstacles.
        points = origin + rays[hit] * dist[hit, None]
        tall = (points[:, 2] >= OBSTACLE_Z[0]) & (points[:, 2] <= OBSTACLE_Z[1])
        row, col, inside = cells(points[tall, 0] - origin[0], points[tall, 1] - origin[1])
        grid[row[inside], col[inside]] = OCCUPIED
        self.stage_seconds["ray_casting"] += time.perf_counter() - start
        return grid

    def _observation(self) -> dict[str, np.ndarray]:
        rgb, depth = self._camera_images()
        accel = self.data.sensor("accel").data
        gyro = self.data.sensor("gyro").data
        imu = np.concatenate([accel, gyro, [yaw_of(self.data.qpos[3:7])]]).astype(np.float32)
        imu = np.clip(imu, -IMU_LIMIT, IMU_LIMIT)
        goal_delta = (np.asarray(self.layout.goal) - self.data.qpos[:2]).astype(np.float32)
        return {
            "rgb": rgb,
            "depth": depth,
            "occupancy": self._occupancy(),
            "goal_delta": goal_delta,
            "imu": imu,
        }
