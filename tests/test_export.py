"""``navpipe export`` of datasets of several shards, of both envs, as a plain lerobot user loads them, offline.

Datasets come from the real actor loop on the real envs at tiny sizes (one episode per shard, so a few episodes
make several shards); each export is opened in a fresh interpreter with lerobot alone and ``HF_HUB_OFFLINE=1``,
the way a user who downloaded it would, and compared with what the store holds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.cli import main
from pipeline.store import RolloutDataset, export_lerobot
from pipeline.store.manifest import config_hash

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "imagenav": {"resolution": 32, "max_steps": 4},  # 32 px: the smallest lerobot's video codec encodes
    "icemaze": {
        "max_steps": 3,
        "rgb_height": 32,
        "rgb_width": 32,
        "depth_height": 8,
        "depth_width": 12,
        "occupancy_size": 10,
        "lidar_channels": 4,
        "lidar_azimuths": 30,
    },
}
CAMERAS = {"imagenav": "observation.images.rgb_1", "icemaze": "observation.images.rgb"}
ARRAYS = {"imagenav": "observation.state", "icemaze": "observation.depth"}  # compared value for value


def collect(root: Path, env: str, episodes: int = 3, actor: int = 0, first_index: int = 0) -> RolloutDataset:
    """``episodes`` oracle episodes of ``env`` into ``root``, one shard each, both formats."""
    entry = env_entry(env)
    config = resolve_env_config(entry, TINY[env], None)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, config, _probe_schema(entry, config))
    formats = ("lerobot", "mcap")
    play(
        ActorTask(actor, env, config, config_hash(config), "oracle", str(root), formats, 0, first_index, episodes, 1, 1)
    )
    return ds.refresh()


@pytest.fixture(scope="module", params=["imagenav", "icemaze"])
def dataset(request, tmp_path_factory) -> RolloutDataset:
    """3 shards of one env, from two actors (as ``navpipe collect --actors 2`` writes them)."""
    root = tmp_path_factory.mktemp(f"export-{request.param}") / request.param
    collect(root, request.param, episodes=2, actor=0)
    return collect(root, request.param, episodes=1, actor=1, first_index=2)


def env_of(ds: RolloutDataset) -> str:
    return "icemaze" if "IceMaze" in ds.manifest.env_id else "imagenav"


def load_offline(out: Path, repo_id: str, keys: list[str], tmp_path: Path) -> dict:
    """What lerobot alone, offline, in a fresh interpreter outside the repo reads from the export ``out``."""
    code = f"""
        import json, sys
        import numpy as np
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
        ds = LeRobotDataset({repo_id!r}, root={str(out)!r}, video_backend="pyav", depth_output_unit="m")
        frames = [ds[i] for i in range(len(ds))]
        for key in {keys!r}:
            np.save(key + ".npy", np.stack([f[key].numpy() for f in frames]))
        assert not any(m.startswith("pipeline") for m in sys.modules)
        features = {{k: {{"dtype": v["dtype"], "names": v["names"]}} for k, v in ds.features.items()}}
        print(json.dumps({{"repo_id": ds.repo_id, "episodes": ds.num_episodes, "frames": len(ds),
                          "features": features, "video_keys": ds.meta.video_keys,
                          "depth_keys": ds.meta.depth_keys}}))
    """
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    loaded = json.loads(result.stdout.strip().splitlines()[-1])
    loaded["arrays"] = {key: np.load(tmp_path / f"{key}.npy") for key in keys}
    return loaded


def stored(ds: RolloutDataset, key: str) -> np.ndarray:
    return np.concatenate([ep.data[key] for ep in ds.episodes()])


def test_a_dataset_of_several_shards_exports_and_loads_in_lerobot(tmp_path, dataset):
    """IceMaze's 2-D depth and occupancy columns made lerobot's aggregation of 2+ shards raise AttributeError."""
    env = env_of(dataset)
    assert len(dataset.shards(format="lerobot")) == 3
    out = export_lerobot(dataset.root, tmp_path / "export")
    camera, array = CAMERAS[env], ARRAYS[env]
    loaded = load_offline(out, f"local/{env}", [camera, array, "action"], tmp_path)
    assert (loaded["episodes"], loaded["frames"]) == (3, dataset.counts()["frames"])
    rgb = (loaded["arrays"][camera].transpose(0, 2, 3, 1) * 255).round().astype(np.uint8)
    assert np.array_equal(rgb, stored(dataset, camera))  # PNG: lossless
    assert np.array_equal(
        loaded["arrays"][array].reshape(-1, *stored(dataset, array).shape[1:]), stored(dataset, array)
    )
    # lerobot-dataset-viz draws a depth key as a depth image: IceMaze's depth is one, in metres, lossless
    assert loaded["depth_keys"] == (["observation.depth"] if env == "icemaze" else [])
    assert np.array_equal(loaded["arrays"]["action"].reshape(len(rgb), -1), stored(dataset, "action"))


def test_action_and_state_dimensions_are_named(tmp_path, dataset):
    """lerobot's ``names`` of ``action`` and ``observation.state``, in each shard and in the export."""
    env = env_of(dataset)
    action = {
        "imagenav": ["discrete action: 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT"],
        "icemaze": ["vx", "vy", "yaw_rate"],
    }[env]
    shard = dataset.shard_path(dataset.shards(format="lerobot")[0])
    for folder in (shard, export_lerobot(dataset.root, tmp_path / "export")):
        features = json.loads((folder / "meta" / "info.json").read_text())["features"]
        assert features["action"]["names"] == action
        assert features["observation.state"]["names"] == ["x", "y", "yaw"]


def test_shards_written_before_names_export_with_newer_ones(tmp_path, monkeypatch):
    """A dataset whose first shards declare no names (collected before they were filled in) still merges, since
    lerobot merges only equal features; the export names the dimensions."""
    root = tmp_path / "ds"
    with monkeypatch.context() as patch:
        patch.setattr("pipeline.store.schema.Schema.dimension_names", lambda self, name: None)
        collect(root, "imagenav", episodes=2)
    ds = collect(root, "imagenav", episodes=1, first_index=2)
    names = [
        json.loads((ds.shard_path(r) / "meta" / "info.json").read_text())["features"]["action"]["names"]
        for r in ds.shards(format="lerobot")
    ]
    assert names[0] is None and names[-1] is not None
    out = export_lerobot(ds.root, tmp_path / "export")
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 3 and info["features"]["observation.state"]["names"] == ["x", "y", "yaw"]
    assert all(not p.is_symlink() for p in out.rglob("*"))  # the views' links stayed in the scratch folder


def earlier_depth_encoding(monkeypatch) -> None:
    """Make the writer store depth fields as LeRobot shards did before they were depth-map images."""
    from pipeline.store.schema import Schema

    current = Schema.lerobot_features

    def earlier(self, video=False):
        features = current(self, video)
        return {**features, **{k: {**v, "names": None} for k, v in self.lerobot_earlier_features().items()}}

    monkeypatch.setattr(Schema, "lerobot_features", earlier)


def test_shards_with_depth_as_arrays_read_validate_and_export_with_newer_ones(tmp_path, monkeypatch):
    """IceMaze's LeRobot shards stored depth as float arrays before it became lerobot's depth-map image; a dataset
    holding both reads the same depth from either, validates, and exports as depth images."""
    from pipeline.store import validate_dataset

    root = tmp_path / "ds"
    with monkeypatch.context() as patch:
        earlier_depth_encoding(patch)
        collect(root, "icemaze", episodes=1)
    ds = collect(root, "icemaze", episodes=1, first_index=1)
    kinds = [
        json.loads((ds.shard_path(r) / "meta" / "info.json").read_text())["features"]["observation.depth"]["dtype"]
        for r in ds.shards(format="lerobot")
    ]
    assert kinds == ["float32", "image"]
    for a, b in zip(ds.episodes(format="lerobot"), ds.episodes(format="mcap"), strict=True):
        assert a.data["observation.depth"].dtype == np.float32
        assert np.array_equal(a.data["observation.depth"], b.data["observation.depth"])
    report = validate_dataset(root)
    assert report.ok, report.render()
    out = export_lerobot(root, tmp_path / "export")
    loaded = load_offline(out, "local/ds", ["observation.depth"], tmp_path)
    assert loaded["depth_keys"] == ["observation.depth"] and loaded["episodes"] == 2
    depth = stored(ds, "observation.depth")
    assert np.array_equal(loaded["arrays"]["observation.depth"].reshape(depth.shape), depth)


def test_video_export_loads_in_lerobot_with_video_features(tmp_path, dataset):
    env = env_of(dataset)
    camera = CAMERAS[env]
    result = main(["export", str(dataset.root), "--to", "lerobot", str(tmp_path / "export"), "--video"])
    assert result == 0
    out = tmp_path / "export"
    loaded = load_offline(out, f"local/{env}", [camera], tmp_path)
    cameras = [f.name for f in dataset.schema.of_kind("image")]
    assert sorted(loaded["video_keys"]) == sorted(cameras)
    assert all(loaded["features"][key]["dtype"] == "video" for key in cameras)
    assert (loaded["episodes"], loaded["frames"]) == (3, dataset.counts()["frames"])
    assert sorted(p.name for p in (out / "videos").iterdir()) == sorted(cameras)
    assert not (out / "images").exists()
    frames = loaded["arrays"][camera].transpose(0, 2, 3, 1) * 255
    assert frames.shape == stored(dataset, camera).shape
    assert np.abs(frames - stored(dataset, camera)).mean() < 40  # lossy, but the same pictures
    assert "video, lerobot's default codec" in (out / "README.md").read_text()


def test_video_of_cameras_too_small_for_the_codec_is_one_line(tmp_path, capsys):
    """SVT-AV1 killed the whole process (SIGFPE) on 16 px frames; the export refuses them before writing."""
    entry = env_entry("synthetic")
    config = resolve_env_config(entry, {"resolution": 16, "max_steps": 3}, None)
    root = tmp_path / "ds"
    RolloutDataset.open_for_append(root, entry.gym_id, config, _probe_schema(entry, config))
    play(ActorTask(0, "synthetic", config, config_hash(config), "random", str(root), ("mcap",), 0, 0, 1, 1, 1))
    assert main(["export", str(root), "--to", "lerobot", str(tmp_path / "export"), "--video"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "--video needs camera images of at least 32x32" in err[0], err
    assert not (tmp_path / "export").exists()


# ------------------------------------------------------------------ sharing: the repo id


def upload_files(folder: Path) -> list[str]:
    """The files ``HfApi().upload_folder`` (and ``push_to_hub``, which skips ``images/``) would send."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_the_users_repo_id_is_in_the_card_and_opens_the_folder_offline(tmp_path, dataset):
    env = env_of(dataset)
    repo_id = f"alice/{env}-rollouts"
    out = tmp_path / "export"
    assert main(["export", str(dataset.root), "--to", "lerobot", str(out), "--repo-id", repo_id]) == 0
    card = (out / "README.md").read_text()
    assert f"LeRobotDataset({repo_id!r})" in card and f"visualize_dataset?path={repo_id}" in card
    assert "navpipe/" not in card.replace("navpipe/ImageNav", "").replace("navpipe/IceMaze", "")
    loaded = load_offline(out, repo_id, ["action"], tmp_path)
    assert loaded["repo_id"] == repo_id and loaded["episodes"] == 3
    files = upload_files(out)
    assert {"README.md", "meta/info.json", "meta/stats.json", "meta/tasks.parquet"} <= set(files)
    assert any(f.startswith("meta/episodes/") for f in files) and any(f.startswith("data/") for f in files)
    assert {f.split("/")[0] for f in files} == {"README.md", "data", "meta"}  # nothing stray to upload


def test_without_a_repo_id_the_export_claims_no_hub_account(tmp_path, dataset):
    out = export_lerobot(dataset.root, tmp_path / "export")
    card = (out / "README.md").read_text()
    name = dataset.root.name
    assert f"local/{name}" in card and "--repo-id OWNER/NAME" in card
    assert "visualize_dataset" not in card and f"navpipe/{name}" not in card


@pytest.mark.parametrize(
    "repo_id", ["no-owner", "a/b/c", "alice/has space", "alice/-x", "alice/a--b", "alice/" + "x" * 100, "/x"]
)
def test_a_malformed_repo_id_is_one_line_and_writes_nothing(tmp_path, capsys, dataset, repo_id):
    out = tmp_path / "export"
    assert main(["export", str(dataset.root), "--to", "lerobot", str(out), "--repo-id", repo_id]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("navpipe export: error: repo id "), err
    assert "OWNER/NAME" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_the_readmes_push_recipe_tags_lerobots_version():
    """lerobot loads a Hub dataset at its newest version tag; the README's upload_folder recipe must create it."""
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    readme = (ROOT / "README.md").read_text()
    assert f'create_tag(REPO_ID, tag="{CODEBASE_VERSION}", repo_type="dataset")' in readme
    assert "upload_folder(repo_id=REPO_ID, folder_path=" in readme
    assert "--repo-id" in readme
