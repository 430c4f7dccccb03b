"""The public face of the store: :class:`RolloutDataset`, a folder of shards behind one manifest.

Writers (actors) call :meth:`RolloutDataset.open_for_append` and :meth:`RolloutDataset.new_shard`; the learner,
validate, export and notebooks call :meth:`RolloutDataset.open`, then :meth:`episodes` or :meth:`batches`,
filtered by shard, split, env, policy and policy version. Everything goes through the manifest, so only
committed shards are ever read.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

from pipeline.store.batches import EpisodeBatch, iter_batches
from pipeline.store.episode import Episode
from pipeline.store.manifest import (
    FORMATS,
    LOCK_NAME,
    Manifest,
    ShardRecord,
    StoreError,
    compat_hash,
    is_dataset,
    load_manifest,
    locked,
    manifest_path,
    save_manifest,
    shard_location,
)
from pipeline.store.readers import read_record
from pipeline.store.schema import Schema
from pipeline.store.shards import PendingShard, ShardInfo

STORE_ROOT = Path("datasets")


def dataset_root(out: str | Path, root: str | Path = STORE_ROOT) -> Path:
    """A bare name goes under the store root (``datasets/`` unless a stage keeps its sets elsewhere); a path is
    taken as given. Every stage that names a dataset resolves it here, so a name means one folder everywhere."""
    path = Path(out)
    return Path(root) / path if len(path.parts) == 1 and not path.is_absolute() else path


def _config_diff(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    keys = sorted((set(old) | set(new)) - {"split"})
    return [f"{k}: stored {old.get(k)!r}, given {new.get(k)!r}" for k in keys if old.get(k) != new.get(k)]


def _check_writable(root: Path) -> None:
    parent = root if root.exists() else next((p for p in root.parents if p.exists()), Path("/"))
    if not parent.is_dir():
        raise StoreError(f"{parent} is not a folder; pass --out a folder path")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise StoreError(f"cannot write to {parent} (permission denied); pick an --out you can write to")


def _create(root: Path, manifest: Manifest) -> None:
    """Write the first manifest of a new dataset, under the lock so that two racing collects agree on one."""
    if root.exists() and any(p.name != LOCK_NAME for p in root.iterdir()) and not is_dataset(root):
        raise StoreError(f"{root} exists and is not a navpipe dataset; pick a new or empty --out folder")
    root.mkdir(parents=True, exist_ok=True)
    with locked(root):
        if not is_dataset(root):
            save_manifest(root, manifest)


class RolloutDataset:
    """A dataset folder: ``manifest.json``, ``shards/<id>.lerobot/`` and ``shards/<id>.mcap``."""

    def __init__(self, root: Path, manifest: Manifest) -> None:
        self.root = Path(root)
        self.manifest = manifest
        try:
            self.schema = Schema.from_dict(manifest.schema)
        except (KeyError, TypeError, ValueError) as exc:
            raise StoreError(
                f"{manifest_path(self.root)} has a damaged schema ({type(exc).__name__}: {exc}); "
                "restore the manifest from a copy or collect a new dataset"
            ) from None

    # ------------------------------------------------------------ opening

    @classmethod
    def open(cls, root: str | Path) -> RolloutDataset:
        """Open an existing dataset for reading (raises StoreError naming the problem if it is not one)."""
        root = Path(root)
        return cls(root, load_manifest(root))

    @classmethod
    def open_for_append(
        cls, root: str | Path, env_id: str, env_config: dict[str, Any], schema: Schema
    ) -> RolloutDataset:
        """Create the dataset, or open it if its env, env config (split aside) and schema match; else refuse."""
        root = Path(root)
        _check_writable(root)
        if not is_dataset(root):
            _create(root, Manifest(env_id, env_config, compat_hash(env_id, env_config), schema.to_dict()))
        # Checked after creating too: a collect racing this one may have created it first, with another config.
        manifest = load_manifest(root)
        if manifest.env_id != env_id:
            raise StoreError(f"{root} holds {manifest.env_id} episodes, not {env_id}; use another --out for this env")
        if manifest.compat_hash != compat_hash(env_id, env_config):
            diff = "; ".join(_config_diff(manifest.env_config, env_config))
            raise StoreError(
                f"{root} was collected with another env config ({diff}); "
                "collect into another --out, or pass the stored config values"
            )
        if manifest.schema != schema.to_dict():
            raise StoreError(f"{root} stores other fields than this env gives; collect into another --out")
        return cls(root, manifest)

    def refresh(self) -> RolloutDataset:
        """Re-read the manifest (a learner polling for shards that actors committed since)."""
        self.manifest = load_manifest(self.root)
        return self

    def new_shard(self, fmt: str, info: ShardInfo) -> PendingShard:
        """Start writing a shard; it becomes visible only when its ``commit()`` returns."""
        return PendingShard(self.root, fmt, self.schema, info, self.manifest.env_config)

    # ------------------------------------------------------------ selecting

    @property
    def formats(self) -> list[str]:
        """Formats present, in preference order for reading."""
        present = {s.format for s in self.manifest.shards}
        return [f for f in FORMATS if f in present]

    def shards(
        self,
        *,
        split: str | None = None,
        env_id: str | None = None,
        policy: str | None = None,
        policy_version: int | Collection[int] | None = None,
        min_policy_version: int | None = None,
        shard_ids: Collection[str] | None = None,
        format: str | None = None,
    ) -> list[ShardRecord]:
        """Committed shards matching every given filter; one format per shard id (``format`` or the first)."""
        versions = {policy_version} if isinstance(policy_version, int) else policy_version
        if format is not None and format not in FORMATS:
            raise StoreError(f"unknown format {format!r}; known formats: {', '.join(FORMATS)}")
        chosen: dict[str, ShardRecord] = {}
        order = [format] if format else list(FORMATS)
        for s in sorted(
            self.manifest.shards, key=lambda s: (s.shard_id, order.index(s.format) if s.format in order else 9)
        ):
            if (
                s.format not in order
                or s.shard_id in chosen
                or (split is not None and s.split != split)
                or (env_id is not None and s.env_id != env_id)
                or (policy is not None and s.policy != policy)
                or (versions is not None and s.policy_version not in versions)
                or (min_policy_version is not None and s.policy_version < min_policy_version)
                or (shard_ids is not None and s.shard_id not in shard_ids)
            ):
                continue
            chosen[s.shard_id] = s
        return list(chosen.values())

    def shard_path(self, record: ShardRecord) -> Path:
        """The shard on disk; refused if the record or a symlink would lead outside the dataset."""
        return shard_location(self.root, record)

    # ------------------------------------------------------------ reading

    def episodes(
        self, *, fields: Collection[str] | None = None, verify: bool = True, **filters: Any
    ) -> Iterator[Episode]:
        """Stream complete episodes, shard by shard, one episode in memory at a time.

        ``fields`` limits which fields are decoded (all by default); ``filters`` are those of :meth:`shards`.
        ``verify`` checks each shard's files against their manifest checksums before decoding it (the
        default; ``bench/bench_store.py`` measures its cost); counts and MCAP chunk CRCs are checked either way.
        """
        for record in self.shards(**filters):
            yield from read_record(self.root, record, self.schema, fields, verify=verify)

    def batches(
        self,
        batch_size: int,
        *,
        fields: Collection[str] | None = None,
        pad_to: int | None = None,
        drop_last: bool = False,
        shuffle_buffer: int = 0,
        seed: int = 0,
        verify: bool = True,
        **filters: Any,
    ) -> Iterator[EpisodeBatch]:
        """Padded batches of ``batch_size`` whole episodes with masks (see :class:`EpisodeBatch`).

        ``shuffle_buffer`` > 1 shuffles episodes through a buffer of that many (bounded memory), seeded by ``seed``.
        """
        stream = self.episodes(fields=fields, verify=verify, **filters)
        yield from iter_batches(
            stream, batch_size, pad_to=pad_to, drop_last=drop_last, shuffle_buffer=shuffle_buffer, seed=seed
        )

    # ------------------------------------------------------------ facts

    def counts(self, **filters: Any) -> dict[str, int]:
        """Shards, episodes and frames of the selected shards, from the manifest (nothing is read)."""
        shards = self.shards(**filters)
        return {
            "shards": len(shards),
            "episodes": sum(s.episodes for s in shards),
            "frames": sum(s.frames for s in shards),
        }

    def next_seed_index(self, seed: int) -> int:
        """First unused episode index for ``seed``: appending with a used seed continues, never repeats."""
        ends = [s.seed_index_end for s in self.manifest.shards if s.seed == seed]
        return max(ends, default=0)

    def __repr__(self) -> str:
        c = self.counts()
        return (
            f"RolloutDataset({str(self.root)!r}, env={self.manifest.env_id}, formats={self.formats}, {json.dumps(c)})"
        )


def covered_seed_indices(ds: RolloutDataset, seed: int) -> set[int]:
    """Seed indices of ``seed`` that the dataset's shards cover (each shard records its [start, end) range)."""
    covered: set[int] = set()
    for record in ds.manifest.shards:
        if record.seed == seed and record.seed_index_start >= 0:
            covered.update(range(record.seed_index_start, record.seed_index_end))
    return covered


def seed_holes(ds: RolloutDataset, seed: int) -> list[int]:
    """Indices of ``seed`` below its highest stored one that no shard covers: a collection killed before it
    committed them (or one started at a later ``first_index``). A collect plays them before appending."""
    covered = covered_seed_indices(ds, seed)
    return [i for i in range(max(covered, default=-1)) if i not in covered]


def incomplete_shards(ds: RolloutDataset) -> dict[str, list[str]]:
    """Shard id -> the dataset's formats it lacks: a reader of such a format silently misses its episodes."""
    have: dict[str, set[str]] = {}
    for record in ds.manifest.shards:
        have.setdefault(record.shard_id, set()).add(record.format)
    return {
        sid: [f for f in ds.formats if f not in fmts] for sid, fmts in sorted(have.items()) if fmts != set(ds.formats)
    }
