"""The life of a shard: written under a temporary name, finalized, fsynced, renamed, then recorded.

Until :meth:`PendingShard.commit` returns, nothing a reader trusts has changed: readers go through the manifest,
and the manifest lists a shard only after its files are complete and durable under their final name. An actor
killed at any point leaves at worst a ``.tmp.<pid>.*`` entry (or, killed between rename and manifest update, an
unlisted shard); :func:`remove_untrusted` clears both before the next collection appends. A shard written in
several formats is recorded in one manifest update (:func:`commit_together`), so a kill never lists one format
of it without the others.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pipeline.store.episode import Episode
from pipeline.store.lerobot_writer import LeRobotShardWriter
from pipeline.store.manifest import (
    FORMATS,
    SHARDS_DIR,
    ShardRecord,
    StoreError,
    add_shard,
    checksums,
    fsync_path,
    is_plain_name,
    load_manifest,
    locked,
    save_manifest,
    shard_files,
    shard_location,
    shard_relpath,
)
from pipeline.store.mcap_writer import McapShardWriter
from pipeline.store.schema import Schema

TMP_PREFIX = ".tmp."


class ShardWriter(Protocol):
    """One writer per shard and format: add complete episodes, then close (finalize) or abort."""

    format: str
    episodes: int
    frames: int

    def add_episode(self, episode: Episode) -> None: ...
    def close(self) -> None: ...
    def abort(self) -> None: ...


@dataclass(frozen=True)
class ShardInfo:
    """What the actor knows about a shard before writing it; the manifest record adds counts and checksums."""

    shard_id: str
    env_id: str
    env_config_hash: str
    split: str
    policy: str
    policy_version: int
    seed: int
    actor: int


def _fsync_tree(path: Path) -> None:
    for file in shard_files(path):
        fsync_path(file)
    if path.is_dir():
        for folder in sorted({p.parent for p in shard_files(path)} | {path}, reverse=True):
            fsync_path(folder)


class PendingShard:
    """A shard being written under a temporary name in ``root/shards``."""

    def __init__(
        self, root: Path, fmt: str, schema: Schema, info: ShardInfo, env_config: dict[str, Any] | None = None
    ) -> None:
        if fmt not in FORMATS:
            raise StoreError(f"unknown format {fmt!r}; known formats: {', '.join(FORMATS)}")
        if not is_plain_name(info.shard_id):
            raise StoreError(f"shard id {info.shard_id!r} is not a plain name (letters, digits, _ - .)")
        self.root = Path(root)
        self.info = info
        self.format = fmt
        self.final = self.root / shard_relpath(info.shard_id, fmt)
        self.tmp = self.root / SHARDS_DIR / f"{TMP_PREFIX}{os.getpid()}.{info.shard_id}.{fmt}"
        # Not parents=True: a dataset folder removed under a late writer (a dead driver's staging) stays removed.
        self.tmp.parent.mkdir(exist_ok=True)
        if fmt == "lerobot":
            self.writer: ShardWriter = LeRobotShardWriter(self.tmp, schema, repo_id=f"navpipe/{info.shard_id}")
        else:
            shard_info = {"shard_id": info.shard_id, "env_id": info.env_id, "split": info.split}
            self.writer = McapShardWriter(self.tmp, schema, shard_info, env_config)  # the config places the cameras

        self._seed_indices: list[int] = []

    @property
    def episodes(self) -> int:
        return self.writer.episodes

    def add_episode(self, episode: Episode) -> None:
        self.writer.add_episode(episode)
        self._seed_indices.append(int(episode.meta.get("seed_index", -1)))

    def commit(self) -> ShardRecord:
        """Finalize, fsync, rename into place, then record in the manifest: only now is the shard visible."""
        record = self.finish()
        add_shard(self.root, record)
        return record

    def finish(self) -> ShardRecord:
        """Finalize, fsync and rename into place; the record is not yet in the manifest (the shard is unlisted)."""
        self.writer.close()
        _fsync_tree(self.tmp)
        files = checksums(self.tmp)
        size = sum(p.stat().st_size for p in shard_files(self.tmp))
        if self.final.exists():
            raise StoreError(f"{self.final} already exists; two collections used the same seed range")
        os.rename(self.tmp, self.final)
        fsync_path(self.final.parent)
        info = self.info
        record = ShardRecord(
            shard_id=info.shard_id,
            format=self.format,
            path=shard_relpath(info.shard_id, self.format),
            env_id=info.env_id,
            env_config_hash=info.env_config_hash,
            split=info.split,
            policy=info.policy,
            policy_version=info.policy_version,
            seed=info.seed,
            seed_index_start=min(self._seed_indices, default=0),
            seed_index_end=max(self._seed_indices, default=-1) + 1,
            actor=info.actor,
            episodes=self.writer.episodes,
            frames=self.writer.frames,
            bytes=size,
            files=files,
        )
        return record

    def abort(self) -> None:
        self.writer.abort()
        _remove(self.tmp)


def commit_together(root: Path, shards: list[PendingShard]) -> list[ShardRecord]:
    """Commit one shard's formats with a single manifest update: listed in all of them or in none.

    Should one format fail to finish, the others (already renamed, still unlisted) are removed with it.
    """
    records: list[ShardRecord] = []
    try:
        for shard in shards:
            records.append(shard.finish())
    except BaseException:
        for record in records:
            _remove(Path(root) / record.path)
        for shard in shards[len(records) :]:
            shard.abort()
        raise
    record_shards(root, records)
    return records


def record_shards(root: Path, records: list[ShardRecord]) -> None:
    """Add committed shards to the manifest in one rewrite (under the lock, as :func:`add_shard` does)."""
    if not records:
        return
    with locked(root):
        manifest = load_manifest(root)
        listed = {(s.shard_id, s.format) for s in manifest.shards}
        for record in records:
            if (record.shard_id, record.format) in listed:
                raise StoreError(f"shard {record.shard_id} ({record.format}) is already in {root}")
        manifest.shards.extend(records)
        save_manifest(root, manifest)


def drop_shards(root: Path, shard_ids: set[str]) -> list[ShardRecord]:
    """Unlist every format of these shards, then delete their files (killed in between, the files are unlisted
    leftovers the next collect removes); returns the dropped records."""
    with locked(root):
        manifest = load_manifest(root)
        dropped = [s for s in manifest.shards if s.shard_id in shard_ids]
        manifest.shards = [s for s in manifest.shards if s.shard_id not in shard_ids]
        save_manifest(root, manifest)
    for record in dropped:
        _remove(shard_location(Path(root), record))
    return dropped


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists():
        path.unlink()


def _pid_alive(pid: int) -> bool:
    """Whether a writer can still write: a zombie (exited, not yet reaped) counts as dead, as it can write no more."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    try:  # Linux: the state letter follows the parenthesised command name, which may itself hold ")"
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return not Path("/proc/self").exists()  # with /proc, gone since the probe; without, trust the probe
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


pid_alive = _pid_alive  # for writers on this host that must stop once the process they write for is gone


def untrusted_entries(root: Path) -> list[Path]:
    """Entries of ``shards/`` no reader trusts: temporaries of dead writers, and shards the manifest lacks."""
    folder = Path(root) / SHARDS_DIR
    if not folder.is_dir():
        return []
    listed = {s.path for s in load_manifest(root).shards}
    out = []
    for entry in sorted(folder.iterdir()):
        if entry.name.startswith(TMP_PREFIX):
            pid = entry.name[len(TMP_PREFIX) :].split(".", 1)[0]
            if not pid.isdigit() or not _pid_alive(int(pid)):
                out.append(entry)
        elif f"{SHARDS_DIR}/{entry.name}" not in listed:
            out.append(entry)
    return out


def remove_untrusted(root: Path) -> list[Path]:
    """Delete what a crashed collection left behind (call only while holding the collect lock)."""
    entries = untrusted_entries(root)
    for entry in entries:
        _remove(entry)
    return entries
