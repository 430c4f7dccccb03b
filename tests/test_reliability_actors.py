"""Actors die with their collector, and a new collection waits until a dead collector's actors are gone.

SIGKILL of the ``navpipe collect`` parent alone must stop its actors: otherwise they would commit their shards
after the parent was gone, and a collection started at once would store the same seed indices twice. These run
the real CLI on the render-free synthetic env.
"""

from __future__ import annotations

import dataclasses
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.actors import CollectConfig, collect
from pipeline.errors import NavpipeError
from pipeline.store import RolloutDataset

ROOT = Path(__file__).resolve().parents[1]


def _alive(pid: int) -> bool:
    """Running (a zombie, or a pid that is gone, is dead; the test box's init may not reap orphans)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _actor_pids(out: Path) -> set[int]:
    """Pids of the actors writing into ``out`` right now, read from their temporary shard names."""
    folder = out / "shards"
    return {int(p.name.split(".")[2]) for p in folder.glob(".tmp.*")} if folder.is_dir() else set()


def test_actors_die_with_a_sigkilled_collector(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "pipeline.cli", "collect", "--env", "synthetic", "--policy", "oracle"]
    cmd += ["--episodes", "40", "--actors", "2", "--format", "mcap", "--out", str(out), "--no-progress"]
    cmd += ["--episodes-per-shard", "2", "resolution=8", "max_steps=30", "difficulty=hard", "step_seconds=0.1"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        actors: set[int] = set()
        while len(actors) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "the actors never started writing"
            actors |= _actor_pids(out)
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 5
        while any(_alive(pid) for pid in actors) and time.monotonic() < deadline:
            time.sleep(0.05)
        survivors = [pid for pid in actors if _alive(pid)]
    finally:
        for pid in actors:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    assert not survivors, f"actors {survivors} outlived their collector"
    time.sleep(1.0)  # had an actor survived unnoticed, it would commit more shards meanwhile
    assert RolloutDataset.open(out).counts()["episodes"] < 40, "the actors finished without their parent"


def _small(out: Path, episodes: int = 2) -> CollectConfig:
    return CollectConfig(
        env="synthetic",
        policy="random",
        episodes=episodes,
        actors=1,
        in_process=True,
        formats=("mcap",),
        out=str(out),
        env_config={"resolution": 8, "max_steps": 5},
    )


def test_no_collect_while_a_dead_collectors_actors_live(tmp_path):
    out = tmp_path / "ds"
    collect(_small(out), show_progress=False)
    before = (out / "manifest.json").read_bytes()
    # An orphaned actor of a killed collector holds the actors' shared lock for as long as it runs.
    with open(out / "actors.lock", "a") as orphan:
        fcntl.flock(orphan.fileno(), fcntl.LOCK_SH)
        with pytest.raises(NavpipeError, match="actors of an earlier collection"):
            collect(_small(out), show_progress=False)
    assert (out / "manifest.json").read_bytes() == before
    collect(_small(out), show_progress=False)  # once it is gone, collecting goes on
    assert RolloutDataset.open(out).counts()["episodes"] == 4


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_checkpoint_of_another_env_touches_no_stored_data(tmp_path):
    """The policy is loaded and tried on the env in the collector, before the dataset folder is touched."""
    from pipeline.checkpoints.files import save_checkpoint
    from pipeline.models import IceMazeAgent

    run = tmp_path / "icemaze-run"
    save_checkpoint(run, 0, IceMazeAgent(hidden_size=8))
    fresh = tmp_path / "fresh"
    with pytest.raises(NavpipeError, match="does not fit env synthetic"):
        collect(dataclasses.replace(_small(fresh), policy=str(run)), show_progress=False)
    assert not fresh.exists()

    existing = tmp_path / "existing"
    collect(_small(existing), show_progress=False)
    before = _tree(existing)
    for policy in (str(run), str(ROOT / "pyproject.toml")):
        with pytest.raises(NavpipeError, match="does not fit env synthetic|not a navpipe checkpoint"):
            collect(dataclasses.replace(_small(existing), policy=policy), show_progress=False)
    assert _tree(existing) == before, "a refused policy changed the stored dataset"
