"""``navpipe/ImageNav-v1``'s native vector env: N worlds stepped as arrays, their panoramas rendered in one
batch per scene.

    envs = gym.make_vec("navpipe/ImageNav-v1", num_envs=32, vectorization_mode="vector_entry_point",
                        config={"renderer": "warp"}, device="cpu")

It plays what a :class:`gymnasium.vector.SyncVectorEnv` of single envs plays, seeded the same way (sub-env i
gets ``seed + i``): the same episodes, rewards, terminations and info keys (tests/test_vector_env.py), because
both play by the same code: each world draws its episodes from an :class:`EpisodeSource`, as a single env does,
and ImageNav's rules (:mod:`.rules`: moves, collisions, success, reward, the oracle's action) are functions over
arrays of worlds that the single env calls with one. What the vector env adds: the room labels of every world in
one array operation (:mod:`.world_grids`), and the panoramas of every world in one scene in one render call
(one Warp launch with ``renderer: warp``; GL renders them one by one). Observations are uint8
``(N, 4, H, W, 3)`` arrays, or torch tensors on ``device`` when it is CUDA (``tensors=True`` asks for tensors on
the CPU too). Autoreset: ``next_step`` (Gymnasium's default) or ``disabled`` (reset finished worlds with
``reset(options={"reset_mask": ...})``, as the actors do).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from pipeline.config import ConfigError
from pipeline.envs.imagenav import rules
from pipeline.envs.imagenav.actions import ACTION_NAMES, NUM_ACTIONS
from pipeline.envs.imagenav.env import EpisodeSource, ImageNavEnv, Scene, SceneCache
from pipeline.envs.imagenav.geodesic import GeodesicField
from pipeline.envs.imagenav.info import world_infos
from pipeline.envs.imagenav.world_grids import WorldGrids

SCENE_CACHE = 256  # compiled scenes kept; each holds an MjModel and its renderer's buffers
AUTORESET_MODES = {"next_step": AutoresetMode.NEXT_STEP, "disabled": AutoresetMode.DISABLED}


class ImageNavVectorEnv(gym.vector.VectorEnv):
    """N ImageNav worlds as one vector env (see the module docstring)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        config: dict | None = None,
        device: str = "cpu",
        tensors: bool | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        **overrides: Any,
    ):
        if num_envs < 1:
            raise ConfigError(f"num_envs={num_envs} must be at least 1")
        self._template = ImageNavEnv(config, **overrides)  # parses and checks the config and the episode set
        self.config = cfg = self._template.config
        self.num_envs = num_envs
        self.device = str(device)
        self.tensors = self.device != "cpu" if tensors is None else bool(tensors)
        self.autoreset_mode = self._autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = None
        self.single_observation_space = self._template.observation_space
        self.single_action_space = self._template.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._scenes = SceneCache(cfg, SCENE_CACHE, self.device)
        episode_set = self._template.episode_source.episode_set
        self._sources = [EpisodeSource(cfg, episode_set, self._scene) for _ in range(num_envs)]
        self._rngs: list[np.random.Generator | None] = [None] * num_envs  # each world's, seeded as a single env's
        self._grids = WorldGrids(num_envs, cfg.layout.grid_resolution)
        self._episodes: list[Any] = [None] * num_envs
        self._scene_of = np.full(num_envs, -1, np.int64)
        self._pose = np.zeros((num_envs, 3))
        self._steps = np.zeros(num_envs, np.int64)
        self._path_length = np.zeros(num_envs)
        self._distance = np.zeros(num_envs)
        self._ended = np.zeros(num_envs, bool)
        res = cfg.resolution
        self._goal = np.zeros((num_envs, 4, res, res, 3), np.uint8)
        self._rgb = None  # the last rendered panorama of every world (numpy, or a tensor on ``device``)
        self._episode_arrays = {
            "start_pose": np.zeros((num_envs, 3)),
            "goal_pose": np.zeros((num_envs, 3)),
            "d0": np.zeros(num_envs),
        }

    @staticmethod
    def _autoreset_mode(mode: str | AutoresetMode) -> AutoresetMode:
        if isinstance(mode, AutoresetMode):
            mode = {v: k for k, v in AUTORESET_MODES.items()}.get(mode, mode.value)
        if mode not in AUTORESET_MODES:
            raise ConfigError(
                f"autoreset_mode={mode!r} is not supported by the native ImageNav vector env; use one of "
                f"{list(AUTORESET_MODES)} (or a SyncVectorEnv for same_step)"
            )
        return AUTORESET_MODES[mode]

    # ---- scenes -------------------------------------------------------------------------------------------
    def _scene(self, scene_id: int) -> Scene:
        """The compiled scene, shared by every world that plays in it."""
        return self._scenes.get(scene_id, self._scene_of.tolist())

    def _render(self, poses: np.ndarray, scene_ids: np.ndarray, tensors: bool):
        """Panoramas (k, 4, H, W, 3) of ``poses``, one batched render per distinct scene."""
        res, eye = self.config.resolution, self.config.eye_height
        if tensors:
            import torch

            out = torch.empty((len(poses), 4, res, res, 3), dtype=torch.uint8, device=self.device)
        else:
            out = np.empty((len(poses), 4, res, res, 3), np.uint8)
        for scene_id in np.unique(scene_ids):
            idx = np.flatnonzero(scene_ids == scene_id)
            scene = self._scenes[int(scene_id)]
            if tensors:
                out[idx] = self._render_tensor(scene, poses[idx], eye)
            else:
                out[idx] = scene.render_poses(poses[idx], eye)
        return out

    def _render_tensor(self, scene: Scene, poses: np.ndarray, eye: float):
        import torch

        if scene.batch_renderer is None:  # GL renders on the host
            return torch.from_numpy(scene.render_poses(poses, eye)).to(self.device)
        from pipeline.envs.warp_rendering import mocap_poses

        return scene.batch_renderer.render_torch(*mocap_poses(poses, eye)).to(self.device)

    # ---- reset --------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (self.num_envs,)):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},)")
        seeds = self._seeds(seed)
        worlds = np.flatnonzero(mask)
        for i in worlds:
            if seeds[i] is not None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        self._start_episodes(worlds, options)
        self._ended[worlds] = False
        none = np.zeros(self.num_envs, bool)
        info = self._infos(none, none, none)
        for key in [k for k in info if not k.startswith("_")]:
            info[f"_{key}"] = mask.copy()  # Gymnasium's layout: only the reset worlds' entries are marked
        return self._observe(worlds), info

    def _seeds(self, seed: int | list[int | None] | None) -> list[int | None]:
        """SyncVectorEnv's rule: an int seeds sub-env i with seed + i; a list gives each its own."""
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer):
            return [int(seed) + i for i in range(self.num_envs)]
        if len(seed) != self.num_envs:
            raise ValueError(f"got {len(seed)} seeds for num_envs={self.num_envs}; give one per env or one int")
        return list(seed)

    def _start_episodes(self, worlds: np.ndarray, options: dict) -> None:
        """ImageNavEnv.reset for each of ``worlds``, then their goal panoramas in one render per scene."""
        for i in worlds:
            self._start_episode(int(i), options)
        if not len(worlds):
            return
        shown = [self._sources[int(i)].shown_goal(self._episodes[int(i)]) for i in worlds]
        scene_ids = np.array([e.scene_id for e in shown])
        if (scene_ids == self._scene_of[worlds]).all():  # every goal in its world's own scene: one batched render
            self._goal[worlds] = self._render(np.array([e.goal for e in shown]), scene_ids, tensors=False)
            return
        for k, i in enumerate(worlds):  # goal_swap: another scene's goal, loaded for its render
            self._goal[i] = self._scene(int(scene_ids[k])).render_poses(
                np.array([shown[k].goal]), self.config.eye_height
            )[0]

    def _rng(self, i: int) -> np.random.Generator:
        """World i's generator; gym.Env's rule: unseeded, a random seed on first use."""
        if self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random()
        return self._rngs[i]

    def _start_episode(self, i: int, options: dict) -> None:
        """World i's part of ImageNavEnv.reset: draw the episode, load its scene and its goal's field."""
        episode, field_ = self._sources[i].next(options, self._rng(i))
        scene = self._scene(episode.scene_id)
        field_ = field_ or GeodesicField(scene.navigable, episode.goal[:2], scene.apartment.cell_size)
        self._grids.set_world(i, scene, field_, scene.ray_steps)
        self._episodes[i] = episode
        self._scene_of[i] = episode.scene_id
        self._pose[i] = episode.start
        self._steps[i] = 0
        self._path_length[i] = 0.0
        self._distance[i] = field_(*self._pose[i, :2])
        self._episode_arrays["start_pose"][i] = episode.start
        self._episode_arrays["goal_pose"][i] = episode.goal
        self._episode_arrays["d0"][i] = episode.geodesic_distance

    # ---- step ---------------------------------------------------------------------------------------------
    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        bad = (actions < 0) | (actions >= NUM_ACTIONS)
        if bad.any():
            names = ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES))
            raise ValueError(f"actions {actions[bad].tolist()} are not among {names}")
        restart = self._ended.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros_like(self._ended)
        if self.autoreset_mode == AutoresetMode.DISABLED and self._ended.any():
            raise RuntimeError(
                f"worlds {np.flatnonzero(self._ended).tolist()} ended; with autoreset_mode=disabled reset them "
                "with reset(options={'reset_mask': ...}) before stepping"
            )
        act = np.where(restart, rules.NO_ACTION, actions)
        self._steps += ~restart
        out = rules.step(self._grids, self._pose, self._distance, self._steps, act, self.config)
        self._pose, self._distance = out.pose, out.distance
        self._path_length += out.moved
        self._start_episodes(np.flatnonzero(restart), {})  # NEXT_STEP: finished worlds start anew instead
        end = out.outcome
        self._ended = end.terminated | end.truncated
        info = self._infos(end.success, out.collided, self._ended)
        return self._observe(), out.reward, end.terminated, end.truncated, info

    # ---- observations and info ----------------------------------------------------------------------------
    def _observe(self, worlds: np.ndarray | None = None) -> dict[str, Any]:
        """Every world's panorama: ``worlds`` (all if None) rendered anew, the others as last rendered. A
        partial reset re-renders only the worlds it reset: their poses are the only ones that changed."""
        if worlds is None or self._rgb is None:
            self._rgb = self._render(self._pose, self._scene_of, self.tensors)
        elif len(worlds):
            self._rgb[worlds] = self._render(self._pose[worlds], self._scene_of[worlds], self.tensors)
        rgb = self._rgb.clone() if self.tensors else self._rgb.copy()
        if self.tensors:
            import torch

            goal = torch.from_numpy(self._goal.copy()).to(self.device)
        else:
            goal = self._goal.copy()
        return {"rgb": rgb, "goal": goal}

    def _infos(self, success: np.ndarray, collided: np.ndarray, done: np.ndarray) -> dict[str, Any]:
        """The single env's info keys (:func:`.info.world_infos`), each an array over worlds with its ``_key``
        mask (Gymnasium's layout)."""
        state = {"pose": self._pose, "distance": self._distance, "path_length": self._path_length,
                 "steps": self._steps, "scene_id": self._scene_of}  # fmt: skip
        info = world_infos(self._grids, self.config, self._episodes, self._episode_arrays, state, success, collided,
                           done)  # fmt: skip
        mask = np.ones(self.num_envs, bool)
        return {**info, **{f"_{k}": mask.copy() for k in info}}

    def close_extras(self, **kwargs: Any) -> None:
        self._scenes.close()
        self._template.close()
