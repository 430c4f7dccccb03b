"""A full disk during ``collect`` is one line naming the path and the fix, not an actor's traceback."""

from __future__ import annotations

import errno

import pytest

from pipeline.actors.collect import CollectConfig, _disk_full_path, collect
from pipeline.errors import NavpipeError
from pipeline.store.shards import PendingShard

ICE = {"max_steps": 8, "render_images": False}
WANT = r"^the disk is full writing .*; free space, then run the same collect again \(it fills the missing episodes\)$"


def test_a_full_disk_in_an_in_process_collect_is_one_line(tmp_path, monkeypatch):
    def full(self: PendingShard, episode) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(self.tmp))

    monkeypatch.setattr(PendingShard, "add_episode", full)
    cfg = CollectConfig(
        env="icemaze", policy="oracle", episodes=2, actors=1, in_process=True, out=str(tmp_path / "ds"),
        env_config=ICE, formats=("mcap",),
    )  # fmt: skip
    with pytest.raises(NavpipeError, match=WANT) as info:
        collect(cfg, show_progress=False)
    assert "\n" not in str(info.value) and str(tmp_path / "ds" / "shards") in str(info.value)


def test_a_spawned_actors_full_disk_traceback_becomes_the_path():
    trace = (
        'Traceback (most recent call last):\n  File "actor.py", line 1, in play\n'
        f"OSError: [Errno {errno.ENOSPC}] No space left on device: '/data/ds/shards/.tmp.7.a.mcap'\n"
    )
    assert _disk_full_path({1: "other", 0: trace}) == "/data/ds/shards/.tmp.7.a.mcap"
    assert _disk_full_path({0: "OSError: [Errno 13] Permission denied: '/x'"}) is None
