"""The dataset manifest: the one file that says which shards exist and can be trusted.

A shard is trusted only once it is recorded here, and it is recorded only after its files were finalized,
fsynced and renamed into place (see :mod:`pipeline.store.shards`). The manifest is rewritten whole, to a
temporary file that is fsynced and then ``os.replace``d over the old one, so a reader sees either the old or the
new manifest, never half of one. Actors of one collection add shards concurrently; an ``fcntl`` lock on
``manifest.lock`` serialises their read-modify-write. Nothing time-dependent is stored, so the same collection
gives the same manifest bytes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import NavpipeError

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
FORMATS = ("lerobot", "mcap")


class StoreError(NavpipeError):
    """A dataset or shard is missing, foreign or damaged; the message names it and the fix."""


@dataclass
class ShardRecord:
    """What the manifest knows of one shard: enough to filter it, and to prove it intact (``files``)."""

    shard_id: str
    format: str
    path: str  # relative to the dataset root
    env_id: str
    env_config_hash: str
    split: str
    policy: str
    policy_version: int
    seed: int
    seed_index_start: int  # episodes are seeded from (seed, seed_index); the shard's indices lie in [start, end)
    seed_index_end: int
    actor: int
    episodes: int
    frames: int
    bytes: int
    files: dict[str, str] = field(default_factory=dict)  # path relative to the shard -> sha256

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ShardRecord:
        return cls(**data)


@dataclass
class Manifest:
    """Dataset-level facts (env, env config, schema) and the list of committed shards."""

    env_id: str
    env_config: dict[str, Any]
    compat_hash: str  # hash of the env config without the split: shards must agree on it to share a dataset
    schema: dict[str, Any]
    shards: list[ShardRecord] = field(default_factory=list)
    version: int = MANIFEST_VERSION

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["shards"] = sorted(data["shards"], key=lambda s: (s["shard_id"], s["format"]))
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Manifest:
        shards = [ShardRecord.from_dict(s) for s in data.get("shards", [])]
        return cls(
            env_id=data["env_id"],
            env_config=data["env_config"],
            compat_hash=data["compat_hash"],
            schema=data["schema"],
            shards=shards,
            version=int(data.get("version", 0)),
        )


def compat_hash(env_id: str, env_config: dict[str, Any]) -> str:
    """Hash of what must match for two collections to share a dataset: env id and config, split excluded."""
    shared = {k: v for k, v in env_config.items() if k != "split"}
    blob = json.dumps({"env_id": env_id, "env_config": shared}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def sha256_file(path: Path, block: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            digest.update(chunk)
    return digest.hexdigest()


def fsync_path(path: Path) -> None:
    """fsync a file or a directory (a rename is durable only once its directory is synced)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to a temp file, fsync it, replace ``path`` with it, fsync the directory."""
    tmp = path.with_name(f".{path.name}.tmp.{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1, sort_keys=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent)


def manifest_path(root: Path) -> Path:
    return Path(root) / MANIFEST_NAME


def load_manifest(root: Path) -> Manifest:
    """Read a dataset's manifest, or explain what is wrong with the folder."""
    root = Path(root)
    path = manifest_path(root)
    if not root.is_dir():
        raise StoreError(f"dataset {root} does not exist; collect one with `navpipe collect --out {root}`")
    if not path.is_file():
        raise StoreError(f"{root} is not a navpipe dataset (no {MANIFEST_NAME}); point at a folder made by collect")
    try:
        data = json.loads(path.read_text())
        manifest = Manifest.from_dict(data)
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise StoreError(f"{path} is damaged ({exc}); restore it from a copy or collect a new dataset") from None
    if manifest.version != MANIFEST_VERSION:
        raise StoreError(f"{path} has manifest version {manifest.version}; this navpipe reads {MANIFEST_VERSION}")
    return manifest


def save_manifest(root: Path, manifest: Manifest) -> None:
    write_json_atomic(manifest_path(root), manifest.to_dict())


@contextlib.contextmanager
def locked(root: Path, name: str = "manifest.lock", blocking: bool = True) -> Iterator[None]:
    """Hold an exclusive ``fcntl`` lock on ``root/name``; released by the kernel even if the holder is killed."""
    with open(Path(root) / name, "a") as f:
        flags = fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB)
        try:
            fcntl.flock(f.fileno(), flags)
        except BlockingIOError:
            raise StoreError(
                f"another navpipe process is collecting into {root}; wait for it or pick another --out"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def add_shard(root: Path, record: ShardRecord) -> None:
    """Record a committed shard (under the lock, so concurrent actors never lose each other's shards)."""
    with locked(root):
        manifest = load_manifest(root)
        if any(s.shard_id == record.shard_id and s.format == record.format for s in manifest.shards):
            raise StoreError(f"shard {record.shard_id} ({record.format}) is already in {root}")
        manifest.shards.append(record)
        save_manifest(root, manifest)
