"""``navpipe/ImageNav-v1``: find where a goal panorama was taken, from 4-view RGB panoramas only.

Task as in the paper (section 3): actions MOVE_FORWARD 0.25 m, TURN_LEFT / TURN_RIGHT 10 degrees, STOP; success is
STOP within 1 m geodesic distance of the goal; at most 500 steps. The agent is a disk moving on the 2-D grid of
the apartment; MuJoCo only renders. Rewards (section 4.2): dense ``2.5 * success - delta_geodesic - 0.01`` (eq. 2)
or sparse ``2.5 * success - 0.01`` (eq. 3).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import OrderedDict
from collections.abc import Callable, Iterable
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from pipeline.config import ConfigError
from pipeline.envs.imagenav import rooms, rules
from pipeline.envs.imagenav.actions import (  # the action ids, importable from the env too
    ACTION_NAMES,
    MOVE_FORWARD,  # noqa: F401
    NUM_ACTIONS,
    STOP,  # noqa: F401
    TURN_LEFT,  # noqa: F401
    TURN_RIGHT,  # noqa: F401
)
from pipeline.envs.imagenav.apartment import Apartment, LayoutConfig, apartment_mjcf, generate_apartment
from pipeline.envs.imagenav.cells import to_cells
from pipeline.envs.imagenav.config import ImageNavConfig, make_config
from pipeline.envs.imagenav.episodes import (
    DIFFICULTIES,
    EpisodeSpec,
    NoEpisodeError,
    read_episode_set,
    sample_episode,
)
from pipeline.envs.imagenav.geodesic import GeodesicField
from pipeline.envs.imagenav.info import one_world, world_infos
from pipeline.envs.imagenav.world_grids import WorldGrids
from pipeline.envs.rendering import MultiCameraRenderer, visual_xml

ROOM_TYPES = rooms.ROOM_TYPES
BUILTIN_EPISODE_SETS = {"test-v1": "imagenav_test_v1.json.gz", "val-v1": "imagenav_val_v1.json.gz"}
SINGLE_ENV_SCENES = 4  # compiled scenes a single env keeps (its episode's, and a swapped goal's)


def scene_seed(base_seed: int, scene_id: int) -> int:
    """The generator seed of a scene, from the base seed and the scene id (never from ``hash()``)."""
    return int(np.random.SeedSequence([base_seed, scene_id]).generate_state(1)[0])


@lru_cache(maxsize=128)
def load_apartment(base_seed: int, scene_id: int, layout: LayoutConfig) -> Apartment:
    return generate_apartment(scene_seed(base_seed, scene_id), layout)


def resolve_episode_set(name: str) -> Path:
    if name in BUILTIN_EPISODE_SETS:
        return Path(str(resources.files("pipeline") / "data" / BUILTIN_EPISODE_SETS[name]))
    return Path(name)


def view_directions(yaw: float) -> np.ndarray:
    """Unit vectors of the 4 views (counter-clockwise from the heading), shape (4, 2)."""
    angles = yaw + np.arange(4) * (math.pi / 2)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def ray_steps(apt: Apartment) -> np.ndarray:
    """Distances (m) at which a view ray samples the grid: every half cell, out to the apartment's diagonal."""
    return np.arange(0.0, math.hypot(apt.width, apt.height), apt.cell_size / 2)


def ray_rooms(apt: Apartment, x: float, y: float, directions: np.ndarray, steps: np.ndarray) -> list[np.ndarray]:
    """March rays from (x, y) along the unit ``directions`` (K, 2), sampled at ``steps`` metres, to their first
    wall cell. Per ray: the room id of every sample before that wall, in order (-1 in a doorway), so the last
    room id is the room the ray looks into. A ray that meets no wall keeps all its samples."""
    px = x + directions[:, :1] * steps[None, :]
    py = y + directions[:, 1:] * steps[None, :]
    rows, cols = to_cells(px, py, apt.cell_size, *apt.shape)
    hit = apt.wall_grid[rows, cols]
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), hit.shape[1])
    return [apt.room_grid[rows[k, : first[k]], cols[k, : first[k]]] for k in range(len(directions))]


class Scene:
    """One apartment made ready to play: its grids, MuJoCo model and renderer.

    ``views``: how many of the panorama's cameras to render, from view 0 (which looks along the heading); the
    env renders all 4, the probe set (:mod:`probes.dataset`) view 0 alone. ``cfg.renderer`` picks GL or Warp;
    ``device`` is where Warp renders (``cpu`` or ``cuda``; GL ignores it).
    """

    def __init__(self, scene_id: int, apt: Apartment, cfg: ImageNavConfig, views: int = 4, device: str = "cpu"):
        self.id = scene_id
        self.apartment = apt
        self.navigable = apt.navigable_grid(cfg.agent_radius)
        mjcf = apartment_mjcf(apt, cfg.eye_height, cfg.resolution, visual_xml(cfg.geom_detail))
        self.model = mujoco.MjModel.from_xml_string(mjcf)
        self.data = mujoco.MjData(self.model)
        cams = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, f"view{k}") for k in range(views)]
        self.renderer = MultiCameraRenderer(self.model, cams, cfg.resolution, cfg.resolution)
        self.batch_renderer = None  # the Warp renderer, when cfg.renderer is "warp"
        if cfg.renderer == "warp":
            from pipeline.envs.warp_rendering import WarpMultiCameraRenderer

            names = [f"view{k}" for k in range(views)]
            self.batch_renderer = WarpMultiCameraRenderer(mjcf, names, cfg.resolution, cfg.resolution, device)
        self._ray_steps = ray_steps(apt)
        self._labels: WorldGrids | None = None  # this scene alone, for view_room_types

    @property
    def ray_steps(self) -> np.ndarray:
        """Where a room-label ray samples this scene's grid (:func:`ray_steps`)."""
        return self._ray_steps

    def render_poses(self, poses: np.ndarray, eye_height: float) -> np.ndarray:
        """The views from each (x, y, yaw) row of ``poses``: (k, views, H, W, 3) uint8; one launch with Warp."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if self.batch_renderer is None:
            return np.stack([self.render(x, y, yaw, eye_height) for x, y, yaw in poses])
        from pipeline.envs.warp_rendering import mocap_poses

        return self.batch_renderer.render(*mocap_poses(poses, eye_height))

    def render(self, x: float, y: float, yaw: float, eye_height: float) -> np.ndarray:
        """The views from (x, y) at heading ``yaw``: (views, H, W, 3) uint8."""
        if self.batch_renderer is not None:
            return self.render_poses(np.array([[x, y, yaw]]), eye_height)[0]
        self.data.mocap_pos[0] = (x, y, eye_height)
        self.data.mocap_quat[0] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)
        return self.renderer.render(self.data)

    def view_room_types(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Room type seen at the centre of each of the 4 views: the last room its centre ray crosses before a
        wall, or the agent's own room if none (:meth:`.WorldGrids.view_room_types`, the env's own labels)."""
        if self._labels is None:
            self._labels = WorldGrids(1, self.apartment.cell_size)
            self._labels.set_world(0, self, None, self._ray_steps)
        return self._labels.view_room_types(np.array([[x, y, yaw]], np.float64))[0]

    def close(self) -> None:
        self.renderer.close()
        if self.batch_renderer is not None:
            self.batch_renderer.close()


class SceneCache:
    """Compiled scenes by id, shared by every world that plays in one. Past ``capacity`` the least recently used
    scene is closed (each holds an MjModel, a GL context or Warp buffers), never one a world plays in."""

    def __init__(self, config: ImageNavConfig, capacity: int, device: str = "cpu"):
        self.config, self.capacity, self.device = config, capacity, device
        self._scenes: OrderedDict[int, Scene] = OrderedDict()

    def __getitem__(self, scene_id: int) -> Scene:
        """A scene already loaded (a world plays in it)."""
        return self._scenes[scene_id]

    def get(self, scene_id: int, in_use: Iterable[int] = ()) -> Scene:
        """The scene, compiled on first use; ``in_use``: the scenes worlds play in, which stay."""
        if scene_id in self._scenes:
            self._scenes.move_to_end(scene_id)
            return self._scenes[scene_id]
        apt = load_apartment(self.config.scene_seed, scene_id, self.config.layout)
        self._scenes[scene_id] = Scene(scene_id, apt, self.config, device=self.device)
        excess = len(self._scenes) - self.capacity
        if excess > 0:  # least recently used first
            keep = {*in_use, scene_id}
            for old_id in [s for s in self._scenes if s not in keep][:excess]:
                self._scenes.pop(old_id).close()
        return self._scenes[scene_id]

    def close(self) -> None:
        for scene in self._scenes.values():
            scene.close()
        self._scenes.clear()


class EpisodeSource:
    """The episodes one world plays: a fixed episode set in order (or the subset of it ``episode_subset`` names),
    else episodes drawn from the split's scenes.

    The single env holds one; the vector env one per world, all loading scenes from its shared cache, so a world
    seeded like a single env draws the same episodes. ``next`` draws with the generator it is given (the env's
    ``np_random``), so seeding stays the env's business.
    """

    def __init__(
        self, config: ImageNavConfig, episode_set: list[EpisodeSpec] | None, load_scene: Callable[[int], Scene]
    ):
        self.config = config
        self.episode_set = episode_set
        self.load_scene = load_scene
        self.cursor = 0  # the next seed index played of the episode set
        self.shown: EpisodeSpec | None = None  # with goal_swap, the episode whose goal the last one shows
        subset = config.episode_subset
        if episode_set is not None and subset and max(subset) >= len(episode_set):
            raise ConfigError(
                f"episode_subset names episode {max(subset)} but episode_set={config.episode_set!r} holds "
                f"{len(episode_set)} (0-{len(episode_set) - 1}); pick indices of that set"
            )

    def set_index(self, index: int) -> int:
        """The episode set's index that seed index ``index`` plays: its own, or the subset's ``index``-th."""
        subset = self.config.episode_subset
        if subset:
            return subset[index % len(subset)]
        return index % len(self.episode_set)

    def next(self, options: dict, rng: np.random.Generator) -> tuple[EpisodeSpec, GeodesicField | None]:
        """The next episode and its goal's geodesic field where drawing it computed one (None: not yet).

        ``options`` (those of ``reset``) may give the episode (``episode``), pick a seed index of the episode set
        (``episode_index``: the set's episode of that index, or of the subset's entry there), or fix the scene
        (``scene_id``) or the ``difficulty`` of a drawn one.
        """
        if "episode" in options:
            ep = options["episode"]
            return (ep if isinstance(ep, EpisodeSpec) else EpisodeSpec.from_dict(ep)), None
        if self.episode_set is not None:
            index = int(options.get("episode_index", self.cursor))
            self.cursor = index + 1
            played = self.set_index(index)
            self.shown = self.episode_set[(played + self.config.goal_swap) % len(self.episode_set)]
            return self.episode_set[played], None
        self.shown = None
        return self._draw(options, rng)

    def shown_goal(self, episode: EpisodeSpec) -> EpisodeSpec:
        """The episode whose goal panorama the last ``next`` shows: its own, or with ``goal_swap`` another's."""
        return episode if not self.config.goal_swap or self.shown is None else self.shown

    def _draw(self, options: dict, rng: np.random.Generator) -> tuple[EpisodeSpec, GeodesicField]:
        """A random scene and difficulty (unless ``options`` fix them), then an episode in it; a scene without
        episodes of that difficulty gives way to another, up to 20 tries."""
        cfg = self.config
        scene_ids = cfg.scene_ids()
        for _ in range(20):
            if "scene_id" in options:
                scene_id = int(options["scene_id"])
            else:
                scene_id = int(scene_ids[int(rng.integers(len(scene_ids)))])
            difficulty = options.get("difficulty", cfg.difficulty)
            if difficulty == "any":
                difficulty = list(DIFFICULTIES)[int(rng.integers(3))]
            if difficulty not in DIFFICULTIES:
                raise ConfigError(f"difficulty={difficulty!r} is not one of {list(DIFFICULTIES)}")
            seed = int(rng.integers(2**31 - 1))
            scene = self.load_scene(scene_id)
            try:
                return sample_episode(
                    scene.navigable,
                    scene.apartment.cell_size,
                    np.random.default_rng(seed),
                    difficulty,
                    episode_id=f"{cfg.split}-{scene_id:03d}-{seed:010d}",
                    scene_id=scene_id,
                    split=cfg.split,
                    seed=seed,
                    band=cfg.start_distance,
                )
            except NoEpisodeError:
                if "scene_id" in options:
                    raise
        raise NoEpisodeError("no scene of this split has episodes of the requested difficulty")


class ImageNavEnv(gym.Env):
    """Image-goal navigation in procedurally generated apartments (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: ImageNavConfig | dict | None = None, render_mode: str | None = None, **overrides: Any):
        self.config = make_config(config, **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode={render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        res = self.config.resolution
        panorama = gym.spaces.Box(0, 255, shape=(4, res, res, 3), dtype=np.uint8)
        self.observation_space = gym.spaces.Dict({"rgb": panorama, "goal": panorama})
        self.action_space = gym.spaces.Discrete(NUM_ACTIONS)
        self.room_types = list(ROOM_TYPES)
        self._scenes = SceneCache(self.config, SINGLE_ENV_SCENES)
        self._scene: Scene | None = None
        episode_set = None
        if self.config.episode_set:
            try:
                episode_set, meta = read_episode_set(resolve_episode_set(self.config.episode_set))
            except (FileNotFoundError, ValueError) as exc:
                raise ConfigError(f"episode_set={self.config.episode_set!r}: {exc}") from None
            self._check_episode_set(meta)
        self.episode_source = EpisodeSource(self.config, episode_set, self._load_scene)
        self._grids = WorldGrids(1, self.config.layout.grid_resolution)  # this world's grids, for the rules
        self.episode: EpisodeSpec | None = None
        self.geodesic: GeodesicField | None = None
        self._rgb: np.ndarray | None = None

    def _check_episode_set(self, meta: dict) -> None:
        """An episode set is only valid for the scenes it was drawn in: refuse a mismatched config."""
        cfg = self.config
        expected = {
            "scene_seed": cfg.scene_seed,
            "agent_radius": cfg.agent_radius,
            "layout": json.loads(json.dumps(dataclasses.asdict(cfg.layout))),
            "scene_ids": list(cfg.scene_ids(meta.get("split", cfg.split))),
        }
        for key, value in expected.items():
            if key in meta and meta[key] != value:
                raise ConfigError(
                    f"episode_set={cfg.episode_set!r} was drawn with {key}={meta[key]!r} but this env has "
                    f"{key}={value!r}; use the matching config or regenerate the set with `navpipe episodes`"
                )

    # ---- scenes -------------------------------------------------------------------------------------------
    def _load_scene(self, scene_id: int) -> Scene:
        return self._scenes.get(scene_id, [self._scene.id] if self._scene is not None else [])

    @property
    def scene(self) -> Scene:
        """The current episode's compiled scene (renderer, grids), for analysis tools and benchmarks."""
        assert self._scene is not None, "call reset() first"
        return self._scene

    @property
    def pose(self) -> np.ndarray:
        """The agent's (x, y, yaw): privileged state, for reference policies and analysis only."""
        return self._pose.copy()

    @property
    def apartment(self) -> Apartment:
        assert self._scene is not None, "call reset() first"
        return self._scene.apartment

    @property
    def navigable(self) -> np.ndarray:
        assert self._scene is not None, "call reset() first"
        return self._scene.navigable

    # ---- episodes -----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode, field_ = self.episode_source.next(options or {}, self.np_random)
        self._scene = self._load_scene(episode.scene_id)
        self.episode = episode
        self.geodesic = field_ or GeodesicField(
            self._scene.navigable, episode.goal[:2], self._scene.apartment.cell_size
        )
        self._grids.set_world(0, self._scene, self.geodesic, self._scene.ray_steps)
        self._episode_arrays = {"start_pose": np.array([episode.start], np.float64),
                                "goal_pose": np.array([episode.goal], np.float64),
                                "d0": np.array([episode.geodesic_distance], np.float64)}  # fmt: skip
        self._pose = np.array(episode.start, dtype=np.float64)
        self._steps = 0
        self._path_length = 0.0
        self._distance = self.geodesic(*self._pose[:2])
        shown = self.episode_source.shown_goal(episode)
        self._goal = self._load_scene(shown.scene_id).render(*shown.goal, self.config.eye_height)
        obs = self._observe()
        return obs, self._info(success=False, collided=False, done=False)

    # ---- dynamics: ImageNav's rules (:mod:`.rules`) on this one world ---------------------------------------
    @property
    def grids(self) -> WorldGrids:
        """The current world's grids (N = 1), which the rules read; for the scripted follower."""
        return self._grids

    def is_free(self, x: float, y: float) -> bool:
        """Whether the agent's centre may stand at (x, y)."""
        return bool(rules.is_free(self._grids, np.array([x]), np.array([y]), np.zeros(1, np.int64))[0])

    def step(self, action):
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        action = int(action)
        if not 0 <= action < NUM_ACTIONS:
            raise ValueError(
                f"action {action} is not one of {', '.join(f'{i} {n}' for i, n in enumerate(ACTION_NAMES))}"
            )
        self._steps += 1
        distance, steps, actions = np.array([self._distance]), np.array([self._steps]), np.array([action])
        out = rules.step(self._grids, self._pose[None], distance, steps, actions, self.config)
        self._pose = out.pose[0]
        self._path_length += float(out.moved[0])
        self._distance = float(out.distance[0])
        end = out.outcome
        terminated, truncated, success = bool(end.terminated[0]), bool(end.truncated[0]), bool(end.success[0])
        info = self._info(success, bool(out.collided[0]), terminated or truncated)
        return self._observe(), float(out.reward[0]), terminated, truncated, info

    # ---- observations -------------------------------------------------------------------------------------
    def _observe(self) -> dict[str, np.ndarray]:
        x, y, yaw = self._pose
        self._rgb = self._scene.render(x, y, yaw, self.config.eye_height)
        return {"rgb": self._rgb, "goal": self._goal.copy()}

    def _info(self, success: bool, collided: bool, done: bool) -> dict[str, Any]:
        """The info of :func:`.info.world_infos` for this one world."""
        ep = self.episode
        state = {"pose": self._pose[None], "distance": np.array([self._distance]),
                 "path_length": np.array([self._path_length]), "steps": np.array([self._steps]),
                 "scene_id": np.array([ep.scene_id])}  # fmt: skip
        infos = world_infos(self._grids, self.config, [ep], self._episode_arrays, state, np.array([success]),
                            np.array([collided]), np.array([done]))  # fmt: skip
        return one_world(infos)

    def render(self) -> np.ndarray | None:
        """The current panorama as one strip (views left to right), for videos."""
        if self.render_mode != "rgb_array" or self._rgb is None:
            return None
        return np.concatenate(list(self._rgb), axis=1)

    def close(self) -> None:
        self._scenes.close()
        self._scene = None
