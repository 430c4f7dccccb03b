"""What Foxglove needs from an MCAP shard: every image framed by a camera in the ``/tf`` tree, a calibration per
camera, real log times, and still the same bytes for the same seed; and shards written before any of it read.

Shards come from the real actor loop on the real envs at tiny sizes, and are read back with the ``mcap`` reader
and the Foxglove protobuf schemas alone. The cameras' mounts are held to the envs' own MuJoCo cameras.
"""

from __future__ import annotations

import datetime
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.envs import IMAGENAV_ID
from pipeline.store import RolloutDataset
from pipeline.store.manifest import config_hash
from pipeline.store.schema import layout_for
from pipeline.store.viewer import EPOCH_NS, SEED_SLOT_NS, cameras

TINY = {
    "imagenav": {"resolution": 16, "max_steps": 3},
    "icemaze": {"max_steps": 2, "rgb_height": 8, "rgb_width": 8, "depth_height": 6, "depth_width": 10,
                "occupancy_size": 10, "lidar_channels": 4, "lidar_azimuths": 30},
}  # fmt: skip
YEAR_2000_NS = int(datetime.datetime(2000, 1, 1, tzinfo=datetime.UTC).timestamp()) * 1_000_000_000


def collect(root: Path, env: str, episodes: int = 2, first_index: int = 0, **overrides) -> RolloutDataset:
    """``episodes`` oracle episodes of ``env``, one MCAP shard."""
    entry = env_entry(env)
    config = resolve_env_config(entry, {**TINY[env], **overrides}, None)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, config, _probe_schema(entry, config))
    task = ActorTask(
        0, env, config, config_hash(config), "oracle", str(root), ("mcap",), 0, first_index, episodes, 1, 4
    )
    play(task)
    return ds.refresh()


@pytest.fixture(scope="module", params=["imagenav", "icemaze"])
def dataset(request, tmp_path_factory) -> RolloutDataset:
    return collect(tmp_path_factory.mktemp(f"viewers-{request.param}") / request.param, request.param, first_index=5)


def decoded(path: Path) -> list[tuple[str, str, int, object]]:
    """(topic, schema name, log time, decoded message) of every protobuf message of a shard, in file order."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = [c.topic for c in reader.get_summary().channels.values() if c.message_encoding == "protobuf"]
        return [
            (channel.topic, schema.name, message.log_time, msg)
            for schema, channel, message, msg in reader.iter_decoded_messages(topics=topics, log_time_order=False)
        ]


def transforms(messages) -> list:
    """Every foxglove transform of the shard, on any topic (Foxglove builds one tree of them all)."""
    out = []
    for _, schema, _, msg in messages:
        if schema == "foxglove.FrameTransform":
            out.append(msg)
        elif schema == "foxglove.FrameTransforms":
            out.extend(msg.transforms)
    return out


def rotate(q, v) -> np.ndarray:
    """``v`` rotated by the quaternion ``q``: a protobuf one or an (x, y, z, w) tuple."""
    x, y, z, w = q if isinstance(q, tuple) else (q.x, q.y, q.z, q.w)
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return 2 * u.dot(v) * u + (w * w - u.dot(u)) * v + 2 * w * np.cross(u, v)


def test_every_image_is_framed_in_the_tf_tree_with_a_calibration(dataset):
    (record,) = dataset.shards(format="mcap")
    messages = decoded(dataset.shard_path(record))
    parents = {tf.child_frame_id: tf.parent_frame_id for tf in transforms(messages)}
    calibrations = {topic: msg for topic, schema, _, msg in messages if schema == "foxglove.CameraCalibration"}
    images = [(topic, t, msg) for topic, schema, t, msg in messages if schema == "foxglove.RawImage"]
    assert {topic for topic, _, _ in images} == {f.name for f in dataset.schema.of_kind("image", "depth")}
    for topic, log_time, image in images:
        frame, seen = image.frame_id, []
        while frame in parents and frame not in seen:
            seen.append(frame)
            frame = parents[frame]
        assert frame == "world" and seen and seen[0].endswith("_camera"), (topic, image.frame_id, seen)
        calibration = calibrations[topic + "/camera_info"]
        assert calibration.frame_id == image.frame_id
        assert (calibration.width, calibration.height) == (image.width, image.height)
        assert log_time == image.timestamp.seconds * 10**9 + image.timestamp.nanos
    assert all(t > YEAR_2000_NS for _, _, t, _ in messages)
    first = min(t for _, _, t, _ in messages)
    assert first == EPOCH_NS + 5 * SEED_SLOT_NS  # the episode of seed index 5 starts 5 hours after the epoch
    assert datetime.datetime.fromtimestamp(first / 1e9, datetime.UTC).year == 2025


def test_calibrations_hold_each_cameras_field_of_view(dataset):
    (record,) = dataset.shards(format="mcap")
    messages = decoded(dataset.shard_path(record))
    calibrations = {topic: msg for topic, schema, _, msg in messages if schema == "foxglove.CameraCalibration"}
    fov = {"imagenav": {"rgb": 90, "goal": 90}, "icemaze": {"rgb": 42, "depth": 58}}[
        "icemaze" if "IceMaze" in dataset.schema.env_id else "imagenav"
    ]
    for feature in dataset.schema.of_kind("image", "depth"):
        k = calibrations[feature.name + "/camera_info"].K
        obs = feature.source.split(":")[1]
        assert k[0] == k[4] == pytest.approx((feature.shape[0] / 2) / math.tan(math.radians(fov[obs]) / 2))
        assert (k[2], k[5]) == (feature.shape[1] / 2, feature.shape[0] / 2)


def test_the_panoramas_views_look_counter_clockwise_from_the_heading(tmp_path):
    """View k's optical axis, through ``world`` -> ``base_link`` -> ``rgb_k_camera``, points along heading + k * 90
    degrees, level, at the eye height; the goal views do so from the goal pose."""
    ds = collect(tmp_path / "ds", "imagenav", episodes=1, eye_height=1.1)
    (record,) = ds.shards(format="mcap")
    messages = decoded(ds.shard_path(record))
    tree = {tf.child_frame_id: tf for tf in transforms(messages)}  # the last of each: the episode's final pose
    (episode,) = ds.episodes()
    x, y, yaw = episode.data["observation.state"][-1].astype(float)
    gx, gy, gyaw = episode.meta["goal_pose"]
    for k in range(4):
        for name, heading, origin in ((f"rgb_{k}", yaw, (x, y)), (f"goal_{k}", gyaw, (gx, gy))):
            mount = tree[f"{name}_camera"]
            parent = tree[mount.parent_frame_id]
            axis = rotate(parent.rotation, rotate(mount.rotation, [0, 0, 1]))
            expected = [math.cos(heading + k * math.pi / 2), math.sin(heading + k * math.pi / 2), 0]
            assert axis == pytest.approx(expected, abs=1e-6), name
            down = rotate(parent.rotation, rotate(mount.rotation, [0, 1, 0]))
            assert down == pytest.approx([0, 0, -1], abs=1e-6), name
            position = np.array([parent.translation.x, parent.translation.y, mount.translation.z])
            assert position == pytest.approx([*origin, 1.1], abs=1e-5), name


@pytest.mark.parametrize("dataset", ["icemaze"], indirect=True)  # ImageNav's: tests/test_store.py
def test_same_seed_gives_the_same_icemaze_shard_bytes(tmp_path, dataset):
    """Log times come from the seed index and the env's step (0.75 s here), never the wall clock."""
    again = collect(tmp_path / "again", "icemaze", first_index=5)
    assert [s.files for s in dataset.manifest.shards] == [s.files for s in again.manifest.shards]
    (record,) = dataset.shards(format="mcap")
    times = sorted({t for topic, _, t, _ in decoded(dataset.shard_path(record)) if topic == "/tf"})
    assert np.diff(times).tolist()[:1] == [750_000_000]


def test_shards_written_before_camera_frames_read_the_same(tmp_path, dataset, monkeypatch):
    """A shard as navpipe wrote it before (images framed by their topic, no calibrations, log times from 0)
    reads back to the same episodes as one written now."""
    from pipeline.store import mcap_writer

    (record,) = dataset.shards(format="mcap")
    now = list(dataset.episodes())
    writer = mcap_writer.McapShardWriter(tmp_path / "now.mcap", dataset.schema, {}, dataset.manifest.env_config)
    monkeypatch.setattr(mcap_writer, "cameras", lambda schema, env_config: [])
    monkeypatch.setattr(mcap_writer, "episode_start_ns", lambda seed_index: 0)
    old = mcap_writer.McapShardWriter(tmp_path / "old.mcap", dataset.schema, {}, dataset.manifest.env_config)
    for episode in now:
        writer.add_episode(episode)
        old.add_episode(episode)
    writer.close()
    old.close()
    old_messages = decoded(tmp_path / "old.mcap")
    assert not any(topic.endswith("/camera_info") or topic == "/tf_static" for topic, _, _, _ in old_messages)
    assert min(t for _, _, t, _ in old_messages) == 0
    from pipeline.store.readers import read_mcap_shard

    for path in (tmp_path / "now.mcap", tmp_path / "old.mcap"):
        back = list(read_mcap_shard(path, dataset.schema))
        assert len(back) == len(now)
        for a, b in zip(back, now, strict=True):
            assert a.meta == b.meta and all(np.array_equal(a.data[k], b.data[k]) for k in b.data)


def test_imagenav_cameras_are_the_envs_own():
    """Field of view, height and direction of each panorama camera, against the MuJoCo model the env renders."""
    from pipeline.envs.imagenav.env import ImageNavConfig, ImageNavEnv

    env = ImageNavEnv({"resolution": 16})
    _, info = env.reset(seed=0)
    scene = env.scene
    model, data = scene.model, scene.data
    mujoco.mj_forward(model, data)
    x, y, yaw = info["pose"]
    entry = env_entry("imagenav")
    schema = _probe_schema(entry, resolve_env_config(entry, TINY["imagenav"], None))
    placed = [c for c in cameras(schema, None) if c.topic.startswith("observation.images.rgb_")]
    mounts = {m.obs: m for m in layout_for(IMAGENAV_ID).cameras}
    assert mounts["rgb"].height == ImageNavConfig().eye_height
    for k in range(4):
        cam = model.camera(f"view{k}").id
        assert model.cam_fovy[cam] == mounts["rgb"].fov_degrees == mounts["goal"].fov_degrees
        assert data.cam_xpos[cam] == pytest.approx([x, y, env.config.eye_height], abs=1e-6)
        look = -data.cam_xmat[cam].reshape(3, 3)[:, 2]  # MuJoCo cameras look along -z
        assert look == pytest.approx([math.cos(yaw + k * math.pi / 2), math.sin(yaw + k * math.pi / 2), 0], abs=1e-6)
        world_to_agent = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        optical = rotate(world_to_agent, rotate(placed[k].rotation, [0, 0, 1]))
        assert optical == pytest.approx(look, abs=1e-6)
    env.close()


def test_icemaze_cameras_are_the_envs_own():
    """Mount point, tilt and field of view of the front RGB and depth cameras, against the robot's MJCF."""
    from pipeline.envs.icemaze import IceMazeEnv

    env = IceMazeEnv(rgb_height=8, rgb_width=8, depth_height=6, depth_width=10)
    env.reset(seed=0)
    trunk = [env.data.xpos[env.model.body("robot").id][2]]
    for _ in range(3):
        env.step(np.array([0.3, 0.0, 0.0], np.float32))
        trunk.append(env.data.xpos[env.model.body("robot").id][2])
    schema = _probe_schema(env_entry("icemaze"), resolve_env_config(env_entry("icemaze"), TINY["icemaze"], None))
    placed = {c.topic: c for c in cameras(schema, None)}
    mounts = {m.obs: m for m in layout_for(schema.env_id).cameras}
    for obs, topic in (("rgb", "observation.images.rgb"), ("depth", "observation.depth")):
        cam = env.model.camera(obs)
        assert env.model.cam_fovy[cam.id] == mounts[obs].fov_degrees
        assert env.model.cam_bodyid[cam.id] == env.model.body("robot").id
        ahead, _, above = env.model.cam_pos[cam.id]  # in the trunk's frame
        assert (ahead, above) == pytest.approx((mounts[obs].ahead, 0.04))
        assert np.abs(np.array(trunk) + above - mounts[obs].height).max() < 0.02
        matrix = np.empty(9)
        mujoco.mju_quat2Mat(matrix, env.model.cam_quat[cam.id])
        axes = matrix.reshape(3, 3)  # the camera's x (right), y (up) and z (behind) in the trunk's frame
        optical = np.stack([rotate(placed[topic].rotation, e) for e in np.eye(3)], axis=1)
        assert optical == pytest.approx(axes * [1, -1, -1], abs=1e-3)  # optical: x right, y down, z ahead
    env.close()
