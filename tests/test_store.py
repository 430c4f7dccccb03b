"""The rollout store in one process: round trips, goal-once storage, batches, filters, validate, export, errors.

Datasets come from the real actor loop (``pipeline.actors.actor.play``) run in-process on the render-free
synthetic ImageNav (same spaces and info as ImageNav, 16x16 views), so these tests exercise the code collect
runs without paying for process start-up or rendering.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import CollectConfig, _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.config import ConfigError
from pipeline.errors import NavpipeError
from pipeline.store import RolloutDataset, StoreError, export_lerobot, validate_dataset
from pipeline.store.manifest import config_hash
from pipeline.store.mcap_writer import STEP_TOPIC

ROOT = Path(__file__).resolve().parents[1]
ENV_CONFIG = {"resolution": 16, "max_steps": 25}


def make_dataset(root: Path, episodes: int = 4, formats=("lerobot", "mcap"), seed: int = 0, **env) -> RolloutDataset:
    """Collect ``episodes`` synthetic episodes into ``root`` with one in-process actor (2 sub-envs)."""
    entry = env_entry("synthetic")
    env_config = resolve_env_config(entry, {**ENV_CONFIG, **env}, None)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, env_config, _probe_schema(entry, env_config))
    task = ActorTask(
        actor=0,
        env="synthetic",
        env_config=env_config,
        env_config_hash=config_hash(env_config),
        policy="random",
        root=str(root),
        formats=tuple(formats),
        seed=seed,
        first_index=ds.next_seed_index(seed),
        episodes=episodes,
        num_envs=2,
        episodes_per_shard=2,
    )
    play(task)
    return ds.refresh()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> RolloutDataset:
    return make_dataset(tmp_path_factory.mktemp("store") / "ds", episodes=4)


def assert_same_episodes(a, b, meta: bool = True) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert not meta or x.meta == y.meta
        assert list(x.data) == list(y.data)
        for name in x.data:
            assert x.data[name].dtype == y.data[name].dtype, name
            assert x.data[name].shape == y.data[name].shape, name
            assert np.array_equal(x.data[name], y.data[name]), name


def test_both_formats_read_back_identical(dataset):
    lerobot = list(dataset.episodes(format="lerobot"))
    mcap = list(dataset.episodes(format="mcap"))
    assert_same_episodes(lerobot, mcap)
    assert sum(len(ep) for ep in lerobot) == dataset.counts()["frames"]
    ep = lerobot[0]
    assert ep.data["observation.images.rgb_0"].shape == (len(ep), 16, 16, 3)
    assert ep.data["action"].dtype == np.int64 and ep.data["next.done"][-1, 0]
    assert {"episode_id", "scene_id", "difficulty", "start_pose", "goal_pose", "augmentation_seed"} <= set(ep.meta)
    assert ep.meta["policy"] == "random" and ep.meta["steps"] == len(ep)


def test_episode_matches_what_the_env_played(dataset):
    """Replaying the stored actions from the stored seed reproduces the stored observations and rewards."""
    import gymnasium as gym

    ep = next(dataset.episodes(format="mcap"))
    env = gym.make(dataset.manifest.env_id, config=dataset.manifest.env_config)
    obs, info = env.reset(seed=ep.meta["env_seed"])
    for t in range(len(ep)):
        for view in range(4):
            assert np.array_equal(ep.data[f"observation.images.rgb_{view}"][t], obs["rgb"][view])
            assert np.array_equal(ep.data[f"observation.images.goal_{view}"][t], obs["goal"][view])
        obs, reward, *_ = env.step(int(ep.data["action"][t, 0]))
        assert ep.data["next.reward"][t, 0] == np.float32(reward)


def test_random_policy_log_prob_is_uniform(dataset):
    ep = next(dataset.episodes())
    assert np.allclose(ep.data["policy.log_prob"], np.log(0.25))
    assert (ep.data["policy.version"] == 0).all()


def test_goal_panorama_stored_once_per_episode(dataset):
    from mcap.reader import make_reader

    for record in dataset.shards(format="mcap"):
        with open(dataset.shard_path(record), "rb") as f:
            stats = make_reader(f).get_summary().statistics
            channels = make_reader(f).get_summary().channels
        counts = {channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
        assert counts["observation.images.goal_0"] == record.episodes
        assert counts["observation.images.rgb_0"] == counts[STEP_TOPIC] == record.frames
    for record in dataset.shards(format="lerobot"):
        table = pq.read_table(next(dataset.shard_path(record).glob("data/*/*.parquet")))
        goal = table.column("observation.images.goal_0").combine_chunks().field("bytes").to_pylist()
        episodes = table.column("episode_index").to_pylist()
        assert len({(e, g) for e, g in zip(episodes, goal, strict=True)}) == record.episodes
    ep = next(dataset.episodes())
    assert ep.data["observation.images.goal_0"].strides[0] == 0  # one frame in memory, every frame sees it


def test_next_info_recomputes_the_dense_reward(dataset):
    for ep in dataset.episodes(format="lerobot"):
        d = ep.data["info.geodesic_distance"][:, 0].astype(np.float64)
        d_next = ep.next_info("geodesic_distance")[:, 0].astype(np.float64)
        success = ep.next_info("success")[:, 0]
        reward = 2.5 * success - (d_next - d) - 0.01
        assert np.allclose(reward, ep.data["next.reward"][:, 0], atol=1e-5)


def test_batches_are_padded_with_masks(dataset):
    episodes = list(dataset.episodes(format="mcap"))
    batch = next(dataset.batches(3, format="mcap"))
    lengths = [len(ep) for ep in episodes[:3]]
    assert batch.lengths.tolist() == lengths
    assert batch.mask.shape == (3, max(lengths)) and batch.mask.sum() == sum(lengths)
    rgb = batch.data["observation.images.rgb_0"]
    assert rgb.shape == (3, max(lengths), 16, 16, 3)
    for i, ep in enumerate(episodes[:3]):
        assert np.array_equal(rgb[i, : len(ep)], ep.data["observation.images.rgb_0"])
        assert not rgb[i, len(ep) :].any()
        assert np.array_equal(batch.constants["observation.images.goal_0"][i], ep.data["observation.images.goal_0"][0])
    assert "observation.images.goal_0" not in batch.data
    fields = ["action", "observation.images.rgb_0"]
    small = next(dataset.batches(2, fields=fields, shuffle_buffer=4, seed=1))
    assert set(small.data) == {"action", "observation.images.rgb_0"} and len(small) == 2


def test_shard_filters(dataset):
    assert len(dataset.shards()) == 2 and {s.format for s in dataset.shards()} == {"lerobot"}
    assert len(dataset.shards(format="mcap")) == 2
    assert dataset.shards(split="test") == []
    assert dataset.shards(policy_version=1) == [] and len(dataset.shards(policy_version=0)) == 2
    one = dataset.shards()[0].shard_id
    assert [s.shard_id for s in dataset.shards(shard_ids=[one])] == [one]
    with pytest.raises(StoreError, match="unknown format"):
        dataset.shards(format="hdf5")


def test_validate_ok_and_summary(dataset):
    report = validate_dataset(dataset.root)
    assert report.ok, report.render()
    assert report.summary["episodes"] == 4
    assert report.summary["by_difficulty"]["all"]["episodes"] == 4


def test_same_seed_gives_same_bytes(tmp_path, dataset):
    """MCAP shards are byte-identical. LeRobot parquet embeds a random HF ``datasets`` fingerprint in its
    footer, so there the tables must be equal and every other file byte-identical."""
    again = make_dataset(tmp_path / "again", episodes=4)
    old, new = dataset.manifest.shards, again.manifest.shards
    assert [(s.shard_id, s.format, s.episodes, s.frames) for s in old] == [
        (s.shard_id, s.format, s.episodes, s.frames) for s in new
    ]
    for a, b in zip(old, new, strict=True):
        if a.format == "mcap":
            assert a.files == b.files
            continue
        assert set(a.files) == set(b.files)
        for name in a.files:
            pa_, pb = dataset.shard_path(a) / name, again.shard_path(b) / name
            if name.endswith(".parquet"):
                assert pq.read_table(pa_).equals(pq.read_table(pb)), name
            else:
                assert pa_.read_bytes() == pb.read_bytes(), name


def test_tampered_and_truncated_shards_are_named(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=4)
    mcap, lerobot = ds.shards(format="mcap")[0], ds.shards(format="lerobot")[1]
    mcap_path = ds.shard_path(mcap)
    data = bytearray(mcap_path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    mcap_path.write_bytes(bytes(data))
    parquet = next(ds.shard_path(lerobot).glob("data/*/*.parquet"))
    parquet.write_bytes(parquet.read_bytes()[: parquet.stat().st_size // 2])
    report = validate_dataset(ds.root)
    assert not report.ok and len(report.problems) == 2
    assert any(mcap.path in p and "checksum" in p for p in report.problems)
    assert any(lerobot.path in p and "checksum" in p for p in report.problems)
    from pipeline.cli import main

    assert main(["validate", str(ds.root)]) == 1


def test_unlisted_and_temporary_shards_are_ignored(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=2, formats=("mcap",))
    stray = ds.root / "shards" / ".tmp.999999.s0-i000099-000.mcap"
    stray.write_bytes(b"half a shard")
    report = validate_dataset(ds.root)
    assert report.ok and len(report.warnings) == 1 and "interrupted" in report.warnings[0]
    assert sum(1 for _ in ds.episodes()) == 2


def test_foreign_dataset_refused_and_untouched(tmp_path, dataset):
    before = (dataset.root / "manifest.json").read_bytes()
    with pytest.raises(StoreError, match="another env config.*resolution"):
        make_dataset(dataset.root, episodes=1, resolution=32)
    assert (dataset.root / "manifest.json").read_bytes() == before
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine")
    with pytest.raises(StoreError, match="not a navpipe dataset"):
        make_dataset(tmp_path / "notes", episodes=1)
    assert os.listdir(tmp_path / "notes") == ["a.txt"]


def test_bad_input_messages(tmp_path):
    with pytest.raises(ConfigError, match="unknown"):
        CollectConfig(formats=("lerobot", "hdf5"))
    with pytest.raises(NavpipeError, match="unknown env 'minigrid'"):
        env_entry("minigrid")
    with pytest.raises(StoreError, match="does not exist"):
        RolloutDataset.open(tmp_path / "missing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="not a folder"):
        make_dataset(tmp_path / "file" / "ds", episodes=1)
    report = validate_dataset(tmp_path / "missing")
    assert not report.ok and "does not exist" in report.problems[0]
    assert not (tmp_path / "missing").exists()


def _run_clean(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """Run code in a fresh interpreter outside the repo, so ``pipeline`` cannot even be imported by accident."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )


def test_mcap_shard_readable_with_mcap_and_foxglove_only(tmp_path, dataset):
    record = dataset.shards(format="mcap")[0]
    ep = next(dataset.episodes(shard_ids=[record.shard_id], format="mcap"))
    np.save(tmp_path / "rgb1.npy", ep.data["observation.images.rgb_1"])
    code = f"""
        import json, sys
        import numpy as np
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory
        frames, steps = [], []
        with open({str(dataset.shard_path(record))!r}, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=["observation.images.rgb_1"]):
                assert schema.name == "foxglove.RawImage" and decoded.encoding == "rgb8"
                frames.append(np.frombuffer(decoded.data, np.uint8).reshape(decoded.height, decoded.width, 3))
                if len(frames) == {len(ep)}:
                    break
            for schema, channel, message in reader.iter_messages(topics=["step"]):
                steps.append(json.loads(message.data))  # plain JSON, schema navpipe.Step registered in the file
                if len(steps) == {len(ep)}:
                    break
        assert [s["frame_index"] for s in steps] == list(range({len(ep)}))
        expected = np.load("rgb1.npy")
        assert np.array_equal(np.stack(frames), expected), "frames differ"
        assert not any(m.startswith("pipeline") for m in sys.modules)
        print("ok", len(frames))
    """
    result = _run_clean(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["ok", str(len(ep))]


def test_mcap_shard_holds_frame_transforms_readable_with_mcap_and_foxglove_only(tmp_path, dataset):
    """Foxglove's 3-D panel gets one world -> base_link transform per step, from the stored pose (x, y, yaw)."""
    record = dataset.shards(format="mcap")[0]
    poses = np.concatenate(
        [ep.data["observation.state"] for ep in dataset.episodes(shard_ids=[record.shard_id], format="mcap")]
    )
    np.save(tmp_path / "poses.npy", poses)
    code = f"""
        import math, sys
        import numpy as np
        from mcap.reader import make_reader
        from mcap_protobuf.decoder import DecoderFactory
        rows, times = [], []
        with open({str(dataset.shard_path(record))!r}, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, message, tf in reader.iter_decoded_messages(topics=["/tf"]):
                assert schema.name == "foxglove.FrameTransform", schema.name
                assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "base_link")
                assert tf.translation.z == 0 and tf.rotation.x == 0 and tf.rotation.y == 0
                assert abs(tf.rotation.z ** 2 + tf.rotation.w ** 2 - 1) < 1e-9
                yaw = 2 * math.atan2(tf.rotation.z, tf.rotation.w)
                rows.append((tf.translation.x, tf.translation.y, yaw))
                times.append((message.log_time, tf.timestamp.seconds * 10**9 + tf.timestamp.nanos))
        expected = np.load("poses.npy").astype(np.float64)
        got = np.array(rows)
        assert got.shape == expected.shape, (got.shape, expected.shape)
        assert np.array_equal(got[:, :2], expected[:, :2]), "translations differ"
        dyaw = np.angle(np.exp(1j * (got[:, 2] - expected[:, 2])))
        assert np.abs(dyaw).max() < 1e-6, "rotations differ"
        assert all(a == b for a, b in times) and [a for a, _ in times] == sorted(a for a, _ in times)
        assert not any(m.startswith("pipeline") for m in sys.modules)
        print("ok", len(rows))
    """
    result = _run_clean(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["ok", str(len(poses))]


def test_mcap_without_a_planar_pose_writes_no_transforms(tmp_path, dataset):
    import dataclasses

    from mcap.reader import make_reader

    from pipeline.store.mcap_writer import TF_TOPIC, McapShardWriter, has_planar_pose

    assert has_planar_pose(dataset.schema)
    schema = dataclasses.replace(
        dataset.schema,
        features=tuple(
            dataclasses.replace(f, source="info:other") if f.name == "observation.state" else f
            for f in dataset.schema.features
        ),
    )
    assert not has_planar_pose(schema)
    writer = McapShardWriter(tmp_path / "s.mcap", schema, {})
    writer.add_episode(next(dataset.episodes(format="mcap")))
    writer.close()
    with open(tmp_path / "s.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert TF_TOPIC not in topics and STEP_TOPIC in topics


def test_export_loads_in_fresh_lerobot_process(tmp_path, dataset):
    out = tmp_path / "export"
    export_lerobot(dataset.root, out, repo_id="navpipe/test-export")
    assert "license: apache-2.0" in (out / "README.md").read_text()
    episodes = list(dataset.episodes())
    np.save(tmp_path / "rgb.npy", np.concatenate([ep.data["observation.images.rgb_2"] for ep in episodes]))
    np.save(tmp_path / "action.npy", np.concatenate([ep.data["action"] for ep in episodes]))
    code = f"""
        import sys
        import numpy as np
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        ds = LeRobotDataset("navpipe/test-export", root={str(out)!r}, video_backend="pyav")
        frames = [ds[i] for i in range(len(ds))]
        rgb = np.stack([(f["observation.images.rgb_2"].permute(1, 2, 0).numpy() * 255).round() for f in frames])
        actions = np.stack([f["action"].numpy() for f in frames]).reshape(-1, 1)
        assert np.array_equal(rgb.astype(np.uint8), np.load("rgb.npy")), "images differ"
        assert np.array_equal(actions, np.load("action.npy")), "actions differ"
        assert not any(m.startswith("pipeline") for m in sys.modules)
        print("ok", ds.num_episodes, len(ds))
    """
    result = _run_clean(code, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split()[-3:] == ["ok", "4", str(dataset.counts()["frames"])]
    metas = [json.loads(line) for line in (out / "meta" / "navpipe_episodes.jsonl").read_text().splitlines()]
    assert [m["episode_index"] for m in metas] == [0, 1, 2, 3]
    with pytest.raises(StoreError, match="already exists"):
        export_lerobot(dataset.root, out)


def test_export_converts_mcap_only_datasets(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=2, formats=("mcap",))
    out = export_lerobot(ds.root, tmp_path / "export")
    from pipeline.store.readers import read_lerobot_shard

    assert_same_episodes(list(ds.episodes()), list(read_lerobot_shard(out, ds.schema)), meta=False)


def test_datasets_folder_is_not_a_package():
    assert not (ROOT / "datasets" / "__init__.py").exists()


def test_store_off_plays_the_same_episodes_without_writing(tmp_path):
    """An actor task with no formats plays every assigned episode and writes no shard; ``on_played`` gets the
    seconds from the first reset to the last commit (what a store-off measurement compares)."""
    entry = env_entry("synthetic")
    env_config = resolve_env_config(entry, ENV_CONFIG, None)
    ds = RolloutDataset.open_for_append(tmp_path / "off", entry.gym_id, env_config, _probe_schema(entry, env_config))
    task = ActorTask(0, "synthetic", env_config, config_hash(env_config), "random", str(ds.root), (), 0, 0, 4, 2, 2)
    seconds: list[float] = []
    frames = play(task, on_played=seconds.append)
    assert frames == make_dataset(tmp_path / "on", episodes=4, formats=("mcap",)).counts()["frames"]
    assert len(seconds) == 1 and seconds[0] > 0 and not ds.refresh().shards(format="mcap")


def test_a_collect_stores_its_episodes_in_some_format():
    with pytest.raises(ConfigError, match="formats"):
        CollectConfig(formats=())


def test_an_env_registers_its_own_store_layout():
    """The store names no env but the package's own (the actors register the synthetic stand-in's layout); a
    layout registered again unchanged is a no-op, a different one under a taken id is refused."""
    from pipeline.actors import envs
    from pipeline.store import schema

    assert not hasattr(schema, "SYNTHETIC_ID")
    assert schema.layout_for(envs.SYNTHETIC_ID) is envs.SYNTHETIC_LAYOUT
    schema.register_layout(envs.SYNTHETIC_LAYOUT)
    with pytest.raises(NavpipeError, match="already"):
        schema.register_layout(dataclasses.replace(schema.IMAGENAV_LAYOUT, fps=1))
    with pytest.raises(NavpipeError, match="no layout for env 'navpipe/Unregistered-v0'"):
        schema.layout_for("navpipe/Unregistered-v0")
