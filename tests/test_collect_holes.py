"""Resuming a damaged collection: holes in a seed's indices are filled first, a shard stored in only some of the
dataset's formats is reported and replaced, and actors of a dead driver create nothing.

Datasets come from in-process collects of the render-free synthetic env. The Ray collect that fills a hole is in
tests/test_ray_collect.py, whose module sets the one Ray token of the test session: a second in-process Ray
cluster with other auth settings makes the next one's GCS refuse the driver (InvalidAuthToken).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.actors import CollectConfig, collect
from pipeline.actors.actor import ActorTask, CollectorGone
from pipeline.actors.ray_actors import PlayActor
from pipeline.store import RolloutDataset, validate_dataset
from pipeline.store.manifest import config_hash
from pipeline.store.shards import untrusted_entries

BASE = {"env": "synthetic", "policy": "oracle", "episodes_per_shard": 2, "env_config": {"max_steps": 12}}
MCAP = {**BASE, "formats": ("mcap",)}


def _collect(root: Path, episodes: int, first_index: int | None = None, **extra) -> None:
    settings = {**MCAP, "actors": 1, "in_process": True, **extra}
    if "ray" in extra:
        settings.pop("in_process")
    collect(CollectConfig(**settings, episodes=episodes, first_index=first_index, out=str(root)), show_progress=False)


def _indices(root: Path, fmt: str | None = None) -> list[int]:
    episodes = RolloutDataset.open(root).episodes(fields=["action"], format=fmt)
    return sorted(int(ep.meta["seed_index"]) for ep in episodes)


def _with_hole(root: Path) -> None:
    """Seed 0 holds indices 0..3 and 8..9: what a collect killed before committing 4..7 leaves."""
    _collect(root, 4)
    _collect(root, 2, first_index=8)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_collect_fills_the_holes_of_its_seed_before_appending(tmp_path):
    root = tmp_path / "ds"
    _with_hole(root)
    _collect(root, 6)
    assert _indices(root) == list(range(12))
    report = validate_dataset(root)
    assert report.ok and not report.warnings, report.render()


def test_tasks_cover_the_holes_then_the_indices_after_the_highest_stored_one():
    """Planning only: each actor's share of the indices, cut into contiguous blocks (one shard-id prefix each)."""
    from pipeline.actors.collect import plan_tasks

    cfg = CollectConfig(**MCAP, episodes=6, actors=2)
    tasks = plan_tasks(cfg, [2, 3, 4, 5, 12, 13], lambda actor, first, count: (actor, first, count))
    assert tasks == [[(0, 2, 3)], [(1, 5, 1), (1, 12, 2)]]


def test_validate_warns_of_holes_in_a_seeds_indices(tmp_path):
    root = tmp_path / "ds"
    _with_hole(root)
    report = validate_dataset(root)
    assert report.ok, report.render()
    assert any("seed 0" in w and "4..7" in w for w in report.warnings), report.render()


def _drop_mcap_record(root: Path, shard_id: str) -> None:
    """What a kill between a shard's two format commits left: its LeRobot copy listed, its MCAP one unlisted."""
    manifest = json.loads((root / "manifest.json").read_text())
    manifest["shards"] = [s for s in manifest["shards"] if (s["shard_id"], s["format"]) != (shard_id, "mcap")]
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    shutil.move(root / "shards" / f"{shard_id}.mcap", root / "shards" / f".tmp.{_dead_pid()}.{shard_id}.mcap")


def test_a_shard_lacking_one_of_the_datasets_formats_is_reported_then_replaced(tmp_path):
    root = tmp_path / "ds"
    _collect(root, 4, formats=("lerobot", "mcap"))
    _drop_mcap_record(root, "s0-i000000-001")
    report = validate_dataset(root)
    assert not report.ok and any("s0-i000000-001" in p and "mcap" in p for p in report.problems), report.render()

    _collect(root, 4, formats=("lerobot", "mcap"))  # indices 2..3 again, into both formats, then 4..5
    assert _indices(root, "mcap") == _indices(root, "lerobot") == list(range(6))
    report = validate_dataset(root)
    assert report.ok and not report.warnings, report.render()


def test_a_kill_between_format_commits_lists_neither_format(tmp_path, monkeypatch):
    """The shard's formats are recorded in one manifest update: failing in the second format's commit leaves
    the first one unlisted (a leftover the next collect removes), never listed alone."""
    from pipeline.store import mcap_writer

    root = tmp_path / "ds"
    _collect(root, 2, formats=("lerobot", "mcap"))

    def killed(self):
        raise KeyboardInterrupt("killed between the two formats")

    monkeypatch.setattr(mcap_writer.McapShardWriter, "close", killed)
    with pytest.raises(KeyboardInterrupt):
        _collect(root, 2, formats=("lerobot", "mcap"))
    monkeypatch.undo()
    assert {(s.shard_id, s.format) for s in RolloutDataset.open(root).manifest.shards} == {
        ("s0-i000000-000", "lerobot"),
        ("s0-i000000-000", "mcap"),
    }
    assert validate_dataset(root).ok


def test_a_ray_actor_whose_driver_is_dead_creates_nothing(tmp_path):
    root = tmp_path / "ds"
    _collect(root, 2)
    ds = RolloutDataset.open(root)
    config = ds.manifest.env_config
    staging = root / "shards" / ".tmp.1.ray-a0-r0"
    task = ActorTask(0, "synthetic", config, config_hash(config), "oracle", str(staging), ("mcap",), 0, 2, 2, 1, 2)
    orphan = dataclasses.replace(task, driver_pid=_dead_pid(), driver_host=socket.gethostname())
    with pytest.raises(CollectorGone):
        PlayActor().play(orphan)
    assert not staging.exists() and not untrusted_entries(root)


def test_the_next_collect_clears_a_dead_drivers_staging(tmp_path):
    root = tmp_path / "ds"
    _collect(root, 2)
    staging = root / "shards" / f".tmp.{_dead_pid()}.ray-a0-r0"
    (staging / "shards" / ".tmp.7.s0-i000002-000.mcap").parent.mkdir(parents=True)
    (staging / "shards" / ".tmp.7.s0-i000002-000.mcap").write_bytes(b"half")
    _collect(root, 2)
    assert not staging.exists() and not untrusted_entries(root)
