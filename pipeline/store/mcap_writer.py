"""Write one shard as an MCAP file that Foxglove opens and our reader turns back into the same arrays.

Topics are the field names. Cameras go as ``foxglove.RawImage`` (``rgb8``; depth as ``32FC1``): lossless, and no
PNG codec on the hot path since MCAP's zstd chunk compression already squeezes them (so no
``foxglove.CompressedImage``). 2-D maps go as ``foxglove.Grid``. For Foxglove's 3-D panel, where the stored pose
``observation.state`` is a planar (x, y, yaw) (both envs store ``info["pose"]`` so), every step also has a
``foxglove.FrameTransform`` ``world`` -> ``base_link`` on ``/tf`` and the same pose as a ``foxglove.PoseInFrame``
on ``/pose``; a schema without such a pose gets neither. Each camera the env's layout mounts
(:mod:`pipeline.store.viewer`) has its image's ``frame_id`` set to its camera frame, a ``foxglove.CameraCalibration``
on ``<topic>/camera_info`` and, in one ``foxglove.FrameTransforms`` on ``/tf_static`` per episode, its transform
from ``base_link`` (``world`` -> ``goal`` -> the goal panorama's cameras for ImageNav's goal), so each image sits
in the ``/tf`` tree. These are views for display: the readers ignore them, and the exact values stay in ``step``.
Everything else of a frame (action, rewards, done flags, info, policy outputs, ``observation.state``) is one
JSON message per step on ``step`` (schema ``navpipe.Step``, registered in the file); JSON keeps float32 values
exact because every float32 is exactly representable in the float64 JSON numbers. A field constant within an
episode (the goal panorama) is one message per episode, logged at the episode's first frame. The episode
metadata is one ``navpipe.Episode`` message on ``episode``, logged after the episode's last frame: a reader
knows an episode is complete when it sees it. Log times come from the episode's seed index and step (a fixed
epoch in 2025, :mod:`pipeline.store.viewer`), never the wall clock, so the same collection gives the same bytes.
Shards written before the cameras had frames (images framed by their topic, log times from 0) read the same.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.Vector2_pb2 import Vector2
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from pipeline.store.episode import Episode
from pipeline.store.schema import Feature, Schema
from pipeline.store.viewer import (
    AGENT_FRAME,
    GOAL_FRAME,
    WORLD_FRAME,
    Camera,
    cameras,
    episode_start_ns,
    step_ns,
    yaw_quaternion,
)

STEP_TOPIC = "step"
EPISODE_TOPIC = "episode"
POSE_TOPIC = "/pose"
TF_TOPIC = "/tf"
STATIC_TF_TOPIC = "/tf_static"  # transforms fixed within an episode: the cameras' mounts, the goal pose
CALIBRATION_SUFFIX = "/camera_info"  # a camera's calibration topic is its image topic and this
SHARD_METADATA = "navpipe.shard"
LIBRARY = "navpipe-store"
FRAME_ID = WORLD_FRAME
AGENT_FRAME_ID = AGENT_FRAME
POSE_FIELD = "observation.state"

GRID_TYPES = {
    "uint8": PackedElementField.UINT8,
    "int8": PackedElementField.INT8,
    "uint16": PackedElementField.UINT16,
    "int16": PackedElementField.INT16,
    "uint32": PackedElementField.UINT32,
    "int32": PackedElementField.INT32,
    "float32": PackedElementField.FLOAT32,
    "float64": PackedElementField.FLOAT64,
}


def _json_schema(title: str, properties: dict[str, Any]) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": properties}, sort_keys=True).encode()


def _step_properties(features: list[Feature]) -> dict[str, Any]:
    props: dict[str, Any] = {"episode_index": {"type": "integer"}, "frame_index": {"type": "integer"}}
    for f in features:
        item = {"type": "boolean" if f.dtype == "bool" else "number"}
        props[f.name] = {"type": "array", "items": item, "description": f"{f.dtype} {list(f.shape)}"}
    return props


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def encode_image(feature: Feature, frame: np.ndarray, ns: int, frame_id: str | None = None) -> bytes:
    """A foxglove.RawImage of one camera frame: rgb8 for colour, 32FC1 for depth; framed by its camera frame,
    or by its topic for a camera no layout mounts."""
    h, w = frame.shape[:2]
    if feature.kind == "depth":
        data, encoding, step = np.ascontiguousarray(frame, dtype="<f4").tobytes(), "32FC1", 4 * w
    else:
        data, encoding, step = np.ascontiguousarray(frame).tobytes(), "rgb8", 3 * w
    msg = RawImage(
        timestamp=_timestamp(ns),
        frame_id=frame_id or feature.name,
        width=w,
        height=h,
        encoding=encoding,
        step=step,
        data=data,
    )
    return msg.SerializeToString()


def encode_calibration(camera: Camera, ns: int) -> bytes:
    """A foxglove.CameraCalibration of an ideal pinhole camera (no distortion) in the camera's frame."""
    k, p = camera.intrinsics()
    msg = CameraCalibration(
        timestamp=_timestamp(ns),
        frame_id=camera.frame_id,
        width=camera.width,
        height=camera.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=k,
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=p,
    )
    return msg.SerializeToString()


def encode_grid(feature: Feature, frame: np.ndarray, ns: int, cell_size: float = 0.1) -> bytes:
    """A foxglove.Grid of a 2-D map; one packed field named ``value`` of the map's own dtype."""
    rows, cols = frame.shape
    itemsize = np.dtype(feature.dtype).itemsize
    msg = Grid(
        timestamp=_timestamp(ns),
        frame_id=FRAME_ID,
        pose=Pose(position=Vector3(), orientation=Quaternion(w=1.0)),
        column_count=cols,
        cell_size=Vector2(x=cell_size, y=cell_size),
        row_stride=cols * itemsize,
        cell_stride=itemsize,
        fields=[PackedElementField(name="value", offset=0, type=GRID_TYPES[feature.dtype])],
        data=np.ascontiguousarray(frame).tobytes(),
    )
    return msg.SerializeToString()


def has_planar_pose(schema: Schema) -> bool:
    """Whether the schema stores the agent's planar pose as ``observation.state`` = ``info["pose"]`` (x, y, yaw)."""
    try:
        feature = schema[POSE_FIELD]
    except KeyError:
        return False
    return feature.source == "info:pose" and feature.shape == (3,)


def _yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))


def _transform(parent: str, child: str, ns: int, translation, rotation) -> FrameTransform:
    x, y, z = (float(v) for v in translation)
    qx, qy, qz, qw = (float(v) for v in rotation)
    return FrameTransform(
        timestamp=_timestamp(ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def encode_static_transforms(mounted: list[Camera], goal_pose: list[float] | None, ns: int) -> bytes:
    """One foxglove.FrameTransforms of an episode's fixed transforms: ``world`` -> ``goal`` (the goal pose, when
    the episode has one) and every camera's mount in its parent frame. One message, not one per transform, so
    a viewer that seeks keeps them all (it is handed the last message of each topic)."""
    transforms = []
    if goal_pose is not None and any(c.parent_frame_id == GOAL_FRAME for c in mounted):
        x, y, yaw = (float(v) for v in goal_pose[:3])
        transforms.append(_transform(FRAME_ID, GOAL_FRAME, ns, (x, y, 0.0), yaw_quaternion(yaw)))
    for camera in mounted:
        # Without a goal pose a goal camera hangs from the agent, so that its frame is still in the tree.
        parent = AGENT_FRAME_ID if goal_pose is None else camera.parent_frame_id
        transforms.append(_transform(parent, camera.frame_id, ns, camera.translation, camera.rotation))
    return FrameTransforms(transforms=transforms).SerializeToString()


def encode_pose(pose: np.ndarray, ns: int) -> bytes:
    """The (x, y, yaw) pose as a foxglove.PoseInFrame, for the 3-D panel only (the exact values are in step)."""
    x, y, yaw = (float(v) for v in pose[:3])
    msg = PoseInFrame(
        timestamp=_timestamp(ns),
        frame_id=FRAME_ID,
        pose=Pose(position=Vector3(x=x, y=y), orientation=_yaw_quaternion(yaw)),
    )
    return msg.SerializeToString()


def encode_transform(pose: np.ndarray, ns: int) -> bytes:
    """The (x, y, yaw) pose as a foxglove.FrameTransform ``world`` -> ``base_link`` (z = 0: a planar pose)."""
    x, y, yaw = (float(v) for v in pose[:3])
    msg = FrameTransform(
        timestamp=_timestamp(ns),
        parent_frame_id=FRAME_ID,
        child_frame_id=AGENT_FRAME_ID,
        translation=Vector3(x=x, y=y, z=0.0),
        rotation=_yaw_quaternion(yaw),
    )
    return msg.SerializeToString()


class McapShardWriter:
    """Writes complete episodes into one MCAP file at ``path`` (a temporary shard name)."""

    format = "mcap"

    def __init__(
        self, path: Path, schema: Schema, shard_info: dict[str, str], env_config: dict[str, Any] | None = None
    ) -> None:
        self.path = Path(path)
        self.schema = schema
        self._file = open(self.path, "wb")  # noqa: SIM115  (open for the writer's lifetime; closed in close)
        self._writer = Writer(self._file, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=LIBRARY)
        self._writer.add_metadata(SHARD_METADATA, {**shard_info, "schema": json.dumps(schema.to_dict())})
        self._dt_ns = step_ns(schema, env_config)
        self._planar_pose = has_planar_pose(schema)
        # Cameras hang from base_link, which only a planar pose puts in the tree.
        self._cameras = {c.topic: c for c in cameras(schema, env_config)} if self._planar_pose else {}
        self._channels = self._register_channels()
        self.episodes = 0
        self.frames = 0

    def _register_channels(self) -> dict[str, int]:
        w = self._writer
        image_id = register_schema(w, RawImage)
        grid_id = register_schema(w, Grid)
        steps = self.schema.of_kind("array")
        step_id = w.register_schema(
            "navpipe.Step", SchemaEncoding.JSONSchema, _json_schema("navpipe.Step", _step_properties(steps))
        )
        episode_id = w.register_schema(
            "navpipe.Episode", SchemaEncoding.JSONSchema, _json_schema("navpipe.Episode", {})
        )
        channels = {}
        for f in self.schema.features:
            if f.kind in ("image", "depth", "grid"):
                sid = grid_id if f.kind == "grid" else image_id
                channels[f.name] = w.register_channel(f.name, MessageEncoding.Protobuf, sid)
        if self._planar_pose:
            pose_id = register_schema(w, PoseInFrame)
            tf_id = register_schema(w, FrameTransform)
            channels[POSE_TOPIC] = w.register_channel(POSE_TOPIC, MessageEncoding.Protobuf, pose_id)
            channels[TF_TOPIC] = w.register_channel(TF_TOPIC, MessageEncoding.Protobuf, tf_id)
        if self._cameras:
            static_id = register_schema(w, FrameTransforms)
            calibration_id = register_schema(w, CameraCalibration)
            channels[STATIC_TF_TOPIC] = w.register_channel(STATIC_TF_TOPIC, MessageEncoding.Protobuf, static_id)
            for topic in self._cameras:
                calibration = topic + CALIBRATION_SUFFIX
                channels[calibration] = w.register_channel(calibration, MessageEncoding.Protobuf, calibration_id)
        channels[STEP_TOPIC] = w.register_channel(STEP_TOPIC, MessageEncoding.JSON, step_id)
        channels[EPISODE_TOPIC] = w.register_channel(EPISODE_TOPIC, MessageEncoding.JSON, episode_id)
        return channels

    def _add(self, topic: str, ns: int, data: bytes) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=ns, data=data, publish_time=ns)

    def _add_frame_fields(self, episode: Episode, index: int, t: int, ns: int) -> None:
        for f in self.schema.features:
            if f.kind == "array" or (f.constant and t > 0):
                continue
            frame = episode.data[f.name][t]
            if f.kind == "grid":
                self._add(f.name, ns, encode_grid(f, frame, ns))
            else:
                camera = self._cameras.get(f.name)
                self._add(f.name, ns, encode_image(f, frame, ns, camera.frame_id if camera else None))
        step = {"episode_index": index, "frame_index": t}
        for f in self.schema.of_kind("array"):
            step[f.name] = episode.data[f.name][t].tolist()
        self._add(STEP_TOPIC, ns, json.dumps(step).encode())
        if self._planar_pose:
            pose = episode.data[POSE_FIELD][t]
            self._add(POSE_TOPIC, ns, encode_pose(pose, ns))
            self._add(TF_TOPIC, ns, encode_transform(pose, ns))

    def _add_cameras(self, episode: Episode, ns: int) -> None:
        """The episode's camera transforms and calibrations, at its first frame (before its first images)."""
        goal = episode.meta.get("goal_pose")
        self._add(STATIC_TF_TOPIC, ns, encode_static_transforms(list(self._cameras.values()), goal, ns))
        for topic, camera in self._cameras.items():
            self._add(topic + CALIBRATION_SUFFIX, ns, encode_calibration(camera, ns))

    def add_episode(self, episode: Episode) -> None:
        """Append all frames of one episode, then its metadata message, which marks it complete."""
        index = self.episodes
        seed_index = episode.meta.get("seed_index")
        start = episode_start_ns(int(seed_index) if isinstance(seed_index, int) and seed_index >= 0 else index)
        if self._cameras:
            self._add_cameras(episode, start)
        for t in range(len(episode)):
            self._add_frame_fields(episode, index, t, start + t * self._dt_ns)
        meta = {"episode_index": index, **episode.meta}
        last = start + (len(episode) - 1) * self._dt_ns
        self._add(EPISODE_TOPIC, last + 1, json.dumps(meta, sort_keys=True).encode())
        self.episodes += 1
        self.frames += len(episode)

    def close(self) -> None:
        """Write the summary and footer (``finish``), then close the file."""
        self._writer.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()
        self.path.unlink(missing_ok=True)
