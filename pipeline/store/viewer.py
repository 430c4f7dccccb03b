"""Where and when an MCAP shard's messages happened, for viewers (Foxglove's 3-D and image panels) alone.

The readers take nothing from here: every stored value comes back from the ``step`` message and the image data,
whatever the log times and frames say. Two things are placed:

- **Time**: the frame ``t`` of the episode of seed index ``j`` is logged at ``EPOCH_NS + j * SEED_SLOT_NS +
  t * step``, where ``step`` is one env step of simulated time (IceMaze's ``control_dt``, else ``1 / fps``). It
  is derived from the episode alone, never from the wall clock, so the same seed still gives the same shard
  bytes, and a viewer shows a real date, the seed index in hours after 2025-01-01.
- **Cameras**: each image observation gets a camera frame ``<name>_camera`` (Foxglove's optical convention: +x
  right, +y down, +z into the image) under ``base_link``, or under ``goal`` (the episode's goal pose) for the goal
  panorama, at its :class:`~pipeline.store.schema.CameraMount`, and a pinhole calibration from its image size and
  field of view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pipeline.store.schema import LAYOUTS, CameraMount, Feature, Schema

# 2025-01-01T00:00:00Z in nanoseconds since the Unix epoch: a fixed origin, recorded here, so log times show as a
# real date yet stay reproducible (a wall-clock start would change the bytes of every shard).
EPOCH_NS = 1_735_689_600 * 1_000_000_000
# Seed index j starts j hours after the epoch: longer than any episode as shipped (ImageNav 500 steps of 0.1 s,
# IceMaze 250 of 0.75 s), so a shard's episodes never overlap in time.
SEED_SLOT_NS = 3600 * 1_000_000_000
# Seed indices wrap after this many hours (114 years, to 2139), far inside the uint64 nanoseconds MCAP stores.
SEED_SLOTS = 1_000_000

WORLD_FRAME = "world"
AGENT_FRAME = "base_link"
GOAL_FRAME = "goal"
# base_link (x ahead, y left, z up) -> an optical frame looking ahead (x right, y down, z ahead), as (x, y, z, w)
OPTICAL = (-0.5, 0.5, -0.5, 0.5)

Quaternion = tuple[float, float, float, float]


def step_ns(schema: Schema, env_config: dict[str, Any] | None) -> int:
    """Nanoseconds of one env step: the layout's env config key where the config holds it, else 1 / fps."""
    layout = LAYOUTS.get(schema.env_id)
    key = layout.step_seconds_key if layout else None
    seconds = (env_config or {}).get(key) if key else None
    return round(float(seconds) * 1e9) if seconds else 1_000_000_000 // schema.fps


def episode_start_ns(seed_index: int) -> int:
    """Log time of the first frame of the episode of ``seed_index``."""
    return EPOCH_NS + (seed_index % SEED_SLOTS) * SEED_SLOT_NS


def quaternion_product(a: Quaternion, b: Quaternion) -> Quaternion:
    """The rotation ``a`` after ``b`` (Hamilton product of (x, y, z, w) quaternions)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def yaw_quaternion(yaw: float) -> Quaternion:
    """A turn of ``yaw`` radians about +z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def camera_rotation(yaw: float, pitch: float) -> Quaternion:
    """The optical frame of a camera turned ``yaw`` counter-clockwise and tilted ``pitch`` down (radians)."""
    down = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))  # about +y: the optical axis dips below x
    return quaternion_product(quaternion_product(yaw_quaternion(yaw), down), OPTICAL)


@dataclass(frozen=True)
class Camera:
    """The camera frame of one image field: where it sits in its parent frame and what it sees."""

    topic: str
    frame_id: str
    parent_frame_id: str
    translation: tuple[float, float, float]
    rotation: Quaternion
    width: int
    height: int
    fov_degrees: float

    def intrinsics(self) -> tuple[list[float], list[float]]:
        """``K`` (3x3) and ``P`` (3x4), row-major, of an ideal pinhole with square pixels centred on the image."""
        f = (self.height / 2) / math.tan(math.radians(self.fov_degrees) / 2)
        cx, cy = self.width / 2, self.height / 2
        return [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0], [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]


def frame_name(feature: Feature) -> str:
    """The camera frame of an image field: its last name part, ``observation.images.rgb_2`` -> ``rgb_2_camera``."""
    return f"{feature.name.rsplit('.', 1)[-1]}_camera"


def _mount_of(feature: Feature, mounts: tuple[CameraMount, ...]) -> tuple[CameraMount, int] | None:
    kind, _, rest = feature.source.partition(":")
    key, _, view = rest.partition(":")
    if kind != "obs":
        return None
    for mount in mounts:
        if mount.obs == key:
            return mount, int(view or 0)
    return None


def cameras(schema: Schema, env_config: dict[str, Any] | None) -> list[Camera]:
    """The camera of every image and depth field the layout mounts; a field without a mount gets none."""
    layout = LAYOUTS.get(schema.env_id)
    mounts = layout.cameras if layout else ()
    out = []
    for feature in schema.of_kind("image", "depth"):
        found = _mount_of(feature, mounts)
        if found is None:
            continue
        mount, view = found
        height = float((env_config or {}).get(mount.height_key, mount.height)) if mount.height_key else mount.height
        rotation = camera_rotation(math.radians(view * mount.view_degrees), math.radians(mount.pitch_degrees))
        out.append(
            Camera(
                topic=feature.name,
                frame_id=frame_name(feature),
                parent_frame_id=GOAL_FRAME if mount.at_goal else AGENT_FRAME,
                translation=(mount.ahead, 0.0, height),
                rotation=rotation,
                width=int(feature.shape[1]),
                height=int(feature.shape[0]),
                fov_degrees=mount.fov_degrees,
            )
        )
    return out
