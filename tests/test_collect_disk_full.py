"""A full disk during ``collect`` is one line naming the path and the fix, not an actor's traceback."""

from __future__ import annotations

import errno
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.actors.collect import CollectConfig, _disk_full_path, collect
from pipeline.errors import NavpipeError
from pipeline.store.shards import PendingShard

ROOT = Path(__file__).resolve().parents[1]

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
    shards = Path("/data/ds/shards")
    assert _disk_full_path({1: "other", 0: trace}, shards) == "/data/ds/shards/.tmp.7.a.mcap"
    assert _disk_full_path({0: "OSError: [Errno 13] Permission denied: '/x'"}, shards) is None


def test_pyarrows_full_disk_names_no_path_so_the_shards_folder_is_named():
    trace = (
        'Traceback (most recent call last):\n  File "pyarrow/error.pxi", line 92, in pyarrow.lib.check_status\n'
        f"OSError: [Errno {errno.ENOSPC}] Error writing bytes to file. Detail: [errno 28] No space left on device\n"
        "\nDuring handling of the above exception, another exception occurred:\n\nTraceback (most recent call "
        'last):\n  File "actor.py", line 1, in abort\nRuntimeError: abort failed\n'
    )
    assert _disk_full_path({0: trace}, Path("/data/ds/shards")) == "/data/ds/shards"


def _can_mount_tmpfs(where: Path) -> bool:
    """A private mount namespace (as root, or as a mapped root in a user namespace) can mount a small tmpfs."""
    probe = ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=1m tmpfs {shlex.quote(str(where))}"]
    try:
        return subprocess.run(probe, capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def test_a_really_full_disk_under_spawned_actors_prints_one_line_and_leaves_a_readable_dataset(tmp_path):
    disk, err = tmp_path / "disk", tmp_path / "stderr"
    disk.mkdir()
    if not _can_mount_tmpfs(disk):
        pytest.skip("needs unshare and a tmpfs mount in a private mount namespace")
    ds = disk / "ds"
    python = shlex.quote(sys.executable)
    collect_cmd = (
        f"{python} -m pipeline.cli collect --env icemaze --policy random --episodes 4 --actors 1 --no-progress "
        f"--out {shlex.quote(str(ds))} max_steps=40 episodes_per_shard=1"
    )
    check = f"from pipeline.store.validate import validate_dataset; print(validate_dataset({str(ds)!r}).ok)"
    # The tmpfs lives as long as this namespace, so the dataset is checked inside it.
    script = (
        f"mount -t tmpfs -o size=1m tmpfs {shlex.quote(str(disk))} && {collect_cmd} 2>{shlex.quote(str(err))}; "
        f'echo "rc=$?"; {python} -c {shlex.quote(check)}'
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run(
        ["unshare", "-rm", "sh", "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240
    )
    lines = err.read_text().splitlines()
    assert len(lines) == 1, err.read_text()  # no actor traceback, no pyarrow abort from the actor's exit
    assert lines[0].startswith("navpipe collect: error: the disk is full writing ")
    assert str(ds / "shards") in lines[0]
    assert out.stdout.split() == ["rc=2", "True"], out.stdout + out.stderr
