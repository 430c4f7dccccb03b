"""What a stored frame holds: field names, dtypes and shapes, derived from an env's Gymnasium spaces.

Both formats write from one :class:`Schema`, so the two can never disagree on a field. The per-env part is a
small :class:`EnvLayout` (which ``info`` keys are stored per step, which go into the episode metadata, which
observations are constant within an episode); everything else is derived from the observation and action
spaces, so a new observation key in an env lands in the store without a code change here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from pipeline.envs import ICEMAZE_ID, IMAGENAV_ID, IMAGENAV_V0_ID
from pipeline.envs.imagenav.actions import ACTION_NAMES
from pipeline.errors import NavpipeError

# The unit of a depth field: what the envs give (metres), and what a LeRobot shard's depth images record.
DEPTH_UNIT = "m"


@dataclass(frozen=True)
class CameraMount:
    """Where the camera behind one image observation sits, for viewers (Foxglove's 3-D panel) alone: no reader
    uses it. Positions are in the frame of the stored planar pose (``base_link``: x ahead, z up, on the floor),
    or of the episode's goal pose for a goal image; the field of view is MuJoCo's ``fovy`` (vertical; pixels
    are square). tests/test_store_viewers.py holds ImageNav-v1's and IceMaze's mounts to their MuJoCo cameras
    (v0 can no longer be made)."""

    obs: str  # observation key: "rgb", "goal", "depth"
    fov_degrees: float
    height: float  # metres above the floor
    height_key: str | None = None  # env config key that sets ``height`` when the config has it (eye_height)
    ahead: float = 0.0  # metres ahead of base_link
    pitch_degrees: float = 0.0  # tilt below the horizon
    view_degrees: float = 90.0  # a panorama's view k looks k * this counter-clockwise from the heading
    at_goal: bool = False  # taken at the episode's goal pose (metadata ``goal_pose``), not the agent's


# ImageNav's panorama: 4 cameras at the eye height (config eye_height, 1.25 m by default) looking 0, 90, 180 and
# 270 degrees counter-clockwise from the heading, each 90 degrees wide in v1 (envs/imagenav/apartment.py,
# VIEW_FOV_DEGREES) and MuJoCo's default 45 in v0; the goal panorama is the same rig at the goal pose.
IMAGENAV_CAMERAS = tuple(
    CameraMount(obs, 90.0, 1.25, height_key="eye_height", at_goal=obs == "goal") for obs in ("rgb", "goal")
)
IMAGENAV_V0_CAMERAS = tuple(dataclasses.replace(mount, fov_degrees=45.0) for mount in IMAGENAV_CAMERAS)
# IceMaze's front RGB-D camera (envs/icemaze/robot.py): on a bracket 0.05 m ahead of the trunk's front (0.188 m)
# and 0.04 m above its centre, which stands 0.27-0.28 m above the floor as the robot trots, tilted 10 degrees
# down; 42 degrees (RGB) and 58 degrees (depth) of vertical field of view.
ICEMAZE_CAMERAS = tuple(
    CameraMount(obs, fov, 0.32, ahead=0.2381, pitch_degrees=10.0) for obs, fov in (("rgb", 42.0), ("depth", 58.0))
)


@dataclass(frozen=True)
class EnvLayout:
    """The env-specific part of a schema: how ``info`` is split between steps and episode metadata."""

    env_id: str
    fps: int  # LeRobot needs an integer frame rate; these are step rates, not wall-clock rates
    task: str  # LeRobot's per-frame task string
    step_info: tuple[str, ...]  # stored per step as ``info.<key>`` (what rewards are recomputed from)
    episode_info: tuple[str, ...]  # read from the reset info into the episode metadata
    outcome_info: tuple[str, ...]  # read from the last step's info into the episode metadata
    constant_obs: tuple[str, ...] = ()  # constant within an episode: stored once where the format allows
    state_info: str = "pose"  # info key stored as ``observation.state`` (privileged, analysis only)
    difficulty_key: str | None = None  # episode metadata key that validate groups SR/SPL by
    # LeRobot's per-dimension ``names`` of ``action`` and ``observation.state`` (viewers label plots with them)
    action_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ("x", "y", "yaw")  # info["pose"] of both envs: metres, metres, radians
    cameras: tuple[CameraMount, ...] = ()  # where each image observation was taken, for MCAP viewers
    step_seconds_key: str | None = None  # env config key of one step's simulated seconds (else 1 / fps)


IMAGENAV_LAYOUT = EnvLayout(
    env_id=IMAGENAV_ID,
    fps=10,
    task="Navigate to where the goal panorama was taken.",
    # oracle_action, goal_distance, goal_bearing: labels for imitation and pretraining (envs/imagenav/oracle.py)
    step_info=(
        "geodesic_distance",
        "success",
        "collided",
        "room_type",
        "oracle_action",
        "goal_distance",
        "goal_bearing",
    ),
    episode_info=(
        "episode_id",
        "scene_id",
        "split",
        "difficulty",
        "start_pose",
        "goal_pose",
        "geodesic_start_distance",
        "episode_seed",
    ),
    outcome_info=("success", "spl", "path_length", "geodesic_distance"),
    constant_obs=("goal",),
    difficulty_key="difficulty",
    cameras=IMAGENAV_CAMERAS,
    # One dimension, the discrete action's id; its name lists what each id means.
    action_names=("discrete action: " + ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES)),),
)

ICEMAZE_LAYOUT = EnvLayout(
    env_id=ICEMAZE_ID,
    fps=4,  # one env step is 0.75 s of simulated time (docs/ARCHITECTURE.md section 6); LeRobot wants an int
    task="Reach the goal through the hallway whose ramp is not icy.",
    step_info=("distance_to_goal", "on_ice", "moved", "fell"),
    episode_info=("icy_hallway", "episode_seed"),
    outcome_info=("distance_to_goal", "fell", "termination"),
    action_names=("vx", "vy", "yaw_rate"),  # the velocity command in the robot frame (envs/icemaze/env.py)
    cameras=ICEMAZE_CAMERAS,
    step_seconds_key="control_dt",
)

# The package's envs; an env defined elsewhere adds its own with register_layout.
LAYOUTS = {
    IMAGENAV_ID: IMAGENAV_LAYOUT,
    # read-only: v0 datasets
    IMAGENAV_V0_ID: dataclasses.replace(IMAGENAV_LAYOUT, env_id=IMAGENAV_V0_ID, cameras=IMAGENAV_V0_CAMERAS),
    ICEMAZE_ID: ICEMAZE_LAYOUT,
}


def register_layout(layout: EnvLayout) -> None:
    """Make ``layout`` the store's layout of ``layout.env_id``, so the store can hold an env it does not know
    (call it where the env registers itself with Gymnasium). Registering the same layout again does nothing; a
    different one under a taken id is refused, since datasets already written would no longer match it."""
    known = LAYOUTS.get(layout.env_id)
    if known is not None and known != layout:
        raise NavpipeError(f"env {layout.env_id!r} already has another store layout; register under a new env id")
    LAYOUTS[layout.env_id] = layout


def layout_for(env_id: str) -> EnvLayout:
    """The layout of a known env id, or a clear error naming the known ones."""
    if env_id not in LAYOUTS:
        raise NavpipeError(
            f"the store has no layout for env {env_id!r}; known envs: {sorted(LAYOUTS)} (an env registers "
            "its own with pipeline.store.schema.register_layout)"
        )
    return LAYOUTS[env_id]


@dataclass(frozen=True)
class Feature:
    """One stored per-step field.

    ``kind`` picks the on-disk encoding: ``image`` (HxWx3 uint8: PNG in LeRobot, foxglove.RawImage in MCAP),
    ``depth`` (HxW float32 metres: lerobot's depth-map image, a TIFF, in LeRobot; RawImage 32FC1 in MCAP),
    ``grid`` (2-D map: foxglove.Grid in MCAP) or ``array``
    (everything else, in the step message). ``source`` says where the actor takes the value from:
    ``obs:<key>[:<view>]``, ``info:<key>``, or one of ``action``, ``reward``, ``done``, ``terminated``,
    ``truncated``, ``log_prob``, ``value``, ``version``.
    """

    name: str
    dtype: str
    shape: tuple[int, ...]
    kind: str
    source: str
    constant: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "shape": list(self.shape)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Feature:
        return cls(**{**data, "shape": tuple(data["shape"])})


@dataclass(frozen=True)
class Schema:
    """All fields of a dataset's frames plus the layout they came from; stored in the manifest and shards."""

    env_id: str
    fps: int
    task: str
    features: tuple[Feature, ...]
    episode_info: tuple[str, ...]
    outcome_info: tuple[str, ...]
    difficulty_key: str | None = None

    def __getitem__(self, name: str) -> Feature:
        for feature in self.features:
            if feature.name == name:
                return feature
        raise KeyError(name)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.features]

    def of_kind(self, *kinds: str) -> list[Feature]:
        return [f for f in self.features if f.kind in kinds]

    def to_dict(self) -> dict[str, Any]:
        return {
            "env_id": self.env_id,
            "fps": self.fps,
            "task": self.task,
            "features": [f.to_dict() for f in self.features],
            "episode_info": list(self.episode_info),
            "outcome_info": list(self.outcome_info),
            "difficulty_key": self.difficulty_key,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Schema:
        return cls(
            env_id=data["env_id"],
            fps=int(data["fps"]),
            task=data["task"],
            features=tuple(Feature.from_dict(f) for f in data["features"]),
            episode_info=tuple(data["episode_info"]),
            outcome_info=tuple(data["outcome_info"]),
            difficulty_key=data.get("difficulty_key"),
        )

    def lerobot_features(self, video: bool = False) -> dict[str, dict[str, Any]]:
        """The ``features`` argument of ``LeRobotDataset.create``: images as PNG image features (lossless), or
        with ``video`` as lerobot's video features (its own default codec, lossy, for sharing). A depth field is
        lerobot's depth-map image either way: one float32 TIFF per frame in metres (lossless), which lerobot loads
        as ``(1, H, W)`` in its depth unit and ``lerobot-dataset-viz`` draws as a depth image."""
        out: dict[str, dict[str, Any]] = {}
        for f in self.features:
            if f.kind == "image":
                dtype = "video" if video else "image"
                out[f.name] = {"dtype": dtype, "shape": list(f.shape), "names": ["height", "width", "channels"]}
            elif f.kind == "depth":
                out[f.name] = {
                    "dtype": "image",
                    "shape": [*f.shape, 1],
                    "names": ["height", "width", "channels"],
                    "info": {"is_depth_map": True, "depth_unit": DEPTH_UNIT},
                }
            else:
                out[f.name] = {"dtype": f.dtype, "shape": list(f.shape), "names": self.dimension_names(f.name)}
        return out

    def lerobot_earlier_features(self) -> dict[str, dict[str, Any]]:
        """How LeRobot shards written before depth fields were depth-map images stored them: float32 arrays of
        the field's shape. The reader and validate take either form; export rewrites such shards."""
        return {f.name: {"dtype": f.dtype, "shape": list(f.shape)} for f in self.of_kind("depth")}

    def dimension_names(self, name: str) -> list[str] | None:
        """LeRobot's per-dimension ``names`` of a field: the layout's for ``action`` and ``observation.state``
        when they fit its shape, else None (what lerobot writes when nobody names the dimensions)."""
        layout = LAYOUTS.get(self.env_id)
        names = {"action": layout.action_names, "observation.state": layout.state_names}.get(name) if layout else None
        shape = self[name].shape
        return list(names) if names and len(shape) == 1 and len(names) == shape[0] else None


def _obs_features(key: str, space: gymnasium.Space, layout: EnvLayout) -> list[Feature]:
    """Features for one observation key; a 4-D uint8 panorama becomes one image feature per view."""
    if not isinstance(space, gymnasium.spaces.Box):
        raise NavpipeError(f"observation {key!r} has space {space}; the store handles Box observations only")
    shape, dtype = tuple(int(s) for s in space.shape), np.dtype(space.dtype).name
    constant = key in layout.constant_obs
    is_rgb = dtype == "uint8" and len(shape) >= 3 and shape[-1] == 3
    if is_rgb and len(shape) == 4:
        return [
            Feature(f"observation.images.{key}_{i}", dtype, shape[1:], "image", f"obs:{key}:{i}", constant)
            for i in range(shape[0])
        ]
    if is_rgb and len(shape) == 3:
        return [Feature(f"observation.images.{key}", dtype, shape, "image", f"obs:{key}", constant)]
    if key == "depth" and len(shape) == 2:
        return [Feature(f"observation.{key}", "float32", shape, "depth", f"obs:{key}", constant)]
    if len(shape) == 2 and min(shape) >= 8:
        return [Feature(f"observation.{key}", dtype, shape, "grid", f"obs:{key}", constant)]
    return [Feature(f"observation.{key}", dtype, shape or (1,), "array", f"obs:{key}", constant)]


def _value_dtype_shape(value: Any) -> tuple[str, tuple[int, ...]]:
    """Store dtype and shape of an info value (scalars become shape (1,), floats float32, ints int64)."""
    arr = np.asarray(value)
    if arr.dtype == np.bool_:
        dtype = "bool"
    elif np.issubdtype(arr.dtype, np.integer):
        dtype = "int64"
    elif np.issubdtype(arr.dtype, np.floating):
        dtype = "float32"
    else:
        raise NavpipeError(f"info value {value!r} of type {arr.dtype} cannot be stored per step")
    return dtype, tuple(arr.shape) or (1,)


def _action_feature(space: gymnasium.Space) -> Feature:
    if isinstance(space, gymnasium.spaces.Discrete):
        return Feature("action", "int64", (1,), "array", "action")
    if isinstance(space, gymnasium.spaces.Box):
        return Feature("action", "float32", tuple(int(s) for s in space.shape), "array", "action")
    raise NavpipeError(f"action space {space} is not supported by the store (Discrete or Box only)")


def build_schema(
    env_id: str,
    observation_space: gymnasium.spaces.Dict,
    action_space: gymnasium.Space,
    reset_info: dict[str, Any],
) -> Schema:
    """Derive every stored field from an env's single (not batched) spaces and one reset ``info``."""
    layout = layout_for(env_id)
    features: list[Feature] = []
    for key, space in observation_space.spaces.items():
        features += _obs_features(key, space, layout)
    missing = [k for k in (*layout.step_info, layout.state_info) if k not in reset_info]
    if missing:
        raise NavpipeError(f"env {env_id} gives no info key(s) {missing} at reset; the store layout needs them")
    pose_dtype, pose_shape = _value_dtype_shape(reset_info[layout.state_info])
    features.append(Feature("observation.state", pose_dtype, pose_shape, "array", f"info:{layout.state_info}"))
    features.append(_action_feature(action_space))
    features += [
        Feature("next.reward", "float32", (1,), "array", "reward"),
        Feature("next.done", "bool", (1,), "array", "done"),
        Feature("next.terminated", "bool", (1,), "array", "terminated"),
        Feature("next.truncated", "bool", (1,), "array", "truncated"),
    ]
    for key in layout.step_info:
        dtype, shape = _value_dtype_shape(reset_info[key])
        features.append(Feature(f"info.{key}", dtype, shape, "array", f"info:{key}"))
    features += [
        Feature("policy.log_prob", "float32", (1,), "array", "log_prob"),
        Feature("policy.value", "float32", (1,), "array", "value"),
        Feature("policy.version", "int64", (1,), "array", "version"),
    ]
    return Schema(
        env_id=env_id,
        fps=layout.fps,
        task=layout.task,
        features=tuple(features),
        episode_info=layout.episode_info,
        outcome_info=layout.outcome_info,
        difficulty_key=layout.difficulty_key,
    )
