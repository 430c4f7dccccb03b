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
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import NavpipeError

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1
FORMATS = ("lerobot", "mcap")
SHARDS_DIR = "shards"
LOCK_NAME = "manifest.lock"  # serialises manifest writes (see :func:`locked`)
# A shard id becomes a file name here and in exports: letters, digits, "_", "-", "." and nothing that walks.
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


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
    def from_dict(cls, data: Any, where: str = "shard record") -> ShardRecord:
        """A record from manifest JSON; wrong fields, types, formats, ids or paths are refused."""
        if not isinstance(data, dict):
            raise StoreError(f"{where} is a {type(data).__name__}, not an object")
        names = {f.name for f in dataclasses.fields(cls)}
        missing, unknown = sorted(names - set(data)), sorted(set(data) - names)
        if missing or unknown:
            raise StoreError(f"{where} has missing fields {missing} / unknown fields {unknown}")
        record = cls(**data)
        check_record(record, where)
        return record


def shard_relpath(shard_id: str, fmt: str) -> str:
    """Where a shard lives inside its dataset: the only path a record may name."""
    return f"{SHARDS_DIR}/{shard_id}.{fmt}"


def is_plain_name(name: Any) -> bool:
    """True for a name that is safe as one path component (no separators, no ``..``, no leading dot)."""
    return isinstance(name, str) and bool(_PLAIN_NAME.fullmatch(name)) and ".." not in name


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_inner_path(name: Any) -> bool:
    """A relative POSIX path below a shard folder: no absolute part, no ``..``, no empty or dot component."""
    if not isinstance(name, str) or not name or name.startswith("/") or "\\" in name:
        return False
    return all(part not in ("", ".", "..") for part in name.split("/"))


# One check per annotation of ShardRecord's fields (a field of a new type fails here loudly, not silently).
_FIELD_CHECKS = {
    "str": lambda v: isinstance(v, str),
    "int": _is_int,
    "dict[str, str]": lambda v: isinstance(v, dict) and all(isinstance(k, str) for k in v),
}


def check_record(record: ShardRecord, where: str) -> None:
    """Refuse a record that could make a reader leave the dataset or misread a shard; the message names it."""
    problems = [
        f"{f.name} is {getattr(record, f.name)!r}, expected {f.type}"
        for f in dataclasses.fields(record)
        if not _FIELD_CHECKS[str(f.type)](getattr(record, f.name))
    ]
    if problems:
        raise StoreError(f"{where}: " + "; ".join(problems))
    if record.format not in FORMATS:
        raise StoreError(f"{where}: unknown format {record.format!r}; known formats: {', '.join(FORMATS)}")
    if not is_plain_name(record.shard_id):
        raise StoreError(f"{where}: shard_id {record.shard_id!r} is not a plain name (letters, digits, _ - .)")
    if record.path != shard_relpath(record.shard_id, record.format):
        raise StoreError(
            f"{where}: path {record.path!r} is not {shard_relpath(record.shard_id, record.format)!r}, "
            "the only place a shard may live"
        )
    files = record.files
    one_file = record.format == "mcap"
    if (
        not files
        or not all(isinstance(d, str) for d in files.values())
        or (one_file and set(files) != {"."})
        or (not one_file and not all(_is_inner_path(n) for n in files))
    ):
        raise StoreError(f"{where}: its file list {sorted(files)} is not a valid {record.format} shard's")
    # Unseeded episodes (probe renders) store seed index -1, so only the counts must be non-negative.
    if min(record.episodes, record.frames, record.bytes) < 0 or record.seed_index_end < record.seed_index_start:
        raise StoreError(f"{where}: negative counts, or a seed index range that ends before it starts")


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
    def from_dict(cls, data: Any) -> Manifest:
        """A manifest from its JSON, refusing anything malformed with one :class:`StoreError`."""
        expected = {"env_id": str, "env_config": dict, "compat_hash": str, "schema": dict, "shards": list}
        if not isinstance(data, dict):
            raise StoreError(f"the manifest holds a {type(data).__name__}, not an object")
        for name, kind in expected.items():
            if not isinstance(data.get(name), kind):
                raise StoreError(f"manifest field {name!r} is {data.get(name)!r}, expected a {kind.__name__}")
        version = data.get("version", 0)
        if not _is_int(version):
            raise StoreError(f"manifest field 'version' is {version!r}, expected an int")
        shards = [ShardRecord.from_dict(s, f"shard record {i}") for i, s in enumerate(data["shards"])]
        seen: set[tuple[str, str]] = set()
        for s in shards:
            if (s.shard_id, s.format) in seen:
                raise StoreError(f"shard {s.shard_id} ({s.format}) is recorded twice")
            seen.add((s.shard_id, s.format))
        return cls(
            env_id=data["env_id"],
            env_config=data["env_config"],
            compat_hash=data["compat_hash"],
            schema=data["schema"],
            shards=shards,
            version=version,
        )


def stable_hash(value: Any) -> str:
    """Short sha256 of a JSON value, keys sorted: the same values give the same hash on every machine and run.
    The one hash of configs that the store records (:func:`config_hash`, :func:`compat_hash`)."""
    blob = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def config_hash(env_config: dict[str, Any]) -> str:
    """Hash of the full resolved env config (split included), as each shard record stores it."""
    return stable_hash(env_config)


def compat_hash(env_id: str, env_config: dict[str, Any]) -> str:
    """Hash of what must match for two collections to share a dataset: env id and config, split excluded."""
    shared = {k: v for k, v in env_config.items() if k != "split"}
    return stable_hash({"env_id": env_id, "env_config": shared})


def sha256_file(path: Path, block: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            digest.update(chunk)
    return digest.hexdigest()


def shard_files(path: Path) -> list[Path]:
    """The files of a shard; a symlink (which no writer makes) could lead outside the dataset, so it is refused."""
    entries = [path] if path.is_file() else sorted(path.rglob("*"))
    links = [p for p in entries if p.is_symlink()]
    if links:
        raise StoreError(f"{links[0]} is a symlink; a shard holds only plain files (the dataset was tampered with)")
    return [p for p in entries if p.is_file()]


def checksums(path: Path) -> dict[str, str]:
    """sha256 of every file of a shard, keyed by path relative to the shard (``.`` for a one-file shard)."""
    if path.is_file():
        return {".": sha256_file(path)}
    return {p.relative_to(path).as_posix(): sha256_file(p) for p in shard_files(path)}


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
    try:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1, sort_keys=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk or a kill between open and replace: the old file stays, no temp is left
        tmp.unlink(missing_ok=True)
        raise
    fsync_path(path.parent)


def manifest_path(root: Path) -> Path:
    return Path(root) / MANIFEST_NAME


def is_dataset(root: Path) -> bool:
    """True when ``root`` holds a manifest (says nothing of whether it is intact: :func:`load_manifest` does)."""
    return manifest_path(root).is_file()


def enclosing_dataset(path: Path) -> Path | None:
    """The dataset folder ``path`` lies in (itself included), if any: a stage writing its own outputs there
    would put files in folders the store owns (a later collect removes what its manifest does not list)."""
    path = Path(path).resolve()
    for folder in (path, *path.parents):
        if is_dataset(folder):
            return folder
    return None


def load_manifest(root: Path) -> Manifest:
    """Read a dataset's manifest, or explain what is wrong with the folder."""
    root = Path(root)
    path = manifest_path(root)
    if root.is_file():
        raise StoreError(f"{root} is a file; pass the dataset folder (the one holding {MANIFEST_NAME})")
    if not root.is_dir():
        raise StoreError(f"dataset {root} does not exist; collect one with `navpipe collect --out {root}`")
    if not path.is_file():
        raise StoreError(f"{root} is not a navpipe dataset (no {MANIFEST_NAME}); point at a folder made by collect")
    try:
        manifest = Manifest.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise StoreError(f"{path} is not valid JSON ({exc}); restore it from a copy or collect a new dataset") from None
    except StoreError as exc:
        raise StoreError(f"{path} is damaged: {exc}; restore it from a copy or collect a new dataset") from None
    if manifest.version != MANIFEST_VERSION:
        raise StoreError(f"{path} has manifest version {manifest.version}; this navpipe reads {MANIFEST_VERSION}")
    return manifest


def shard_location(root: Path, record: ShardRecord) -> Path:
    """The shard's path on disk, refused if it (or a symlink in it) leads outside the dataset or is the wrong kind."""
    root = Path(root)
    path = root / record.path
    if not path.resolve().is_relative_to(root.resolve()):
        raise StoreError(f"shard {record.shard_id}: {record.path} leads outside {root}; the dataset was tampered with")
    if path.exists() and path.is_dir() != (record.format == "lerobot"):
        kind = "folder" if record.format == "lerobot" else "file"
        raise StoreError(f"shard {record.shard_id}: {record.path} is not a {kind}, as a {record.format} shard is")
    return path


def save_manifest(root: Path, manifest: Manifest) -> None:
    write_json_atomic(manifest_path(root), manifest.to_dict())


@contextlib.contextmanager
def locked(root: Path, name: str = LOCK_NAME, blocking: bool = True) -> Iterator[None]:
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
