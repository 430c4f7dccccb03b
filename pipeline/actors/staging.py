"""Staging datasets: remote actors write complete shards while the driver stays the manifest's one writer.

A Ray actor may run on any node, and ``fcntl`` locks are not to be trusted across nodes on shared storage. So
a Ray actor never touches the dataset's manifest: each attempt plays its :class:`ActorTask` with the same
``play`` as a local actor, into a private staging dataset inside the real one,
``shards/.tmp.<driver pid>.ray-a<actor>-r<attempt>/`` (its own manifest, the same env config and schema), of
which it is the only writer. The driver *adopts* every shard that staging manifest lists: it renames the shard
into the dataset's ``shards/`` (the same filesystem, so the rename is atomic) and records it in the dataset's
manifest. Only the driver writes that manifest.

A staging manifest lists a shard only after the shard was finalized, fsynced and renamed (PendingShard.commit),
so a killed actor's open shard is never adopted: it stays a temporary of the staging folder and goes with it.
A shard is adopted only once the staging manifest lists it in every format of the task, and all its formats
enter the dataset's manifest in one update, so a kill of the driver never leaves it listed in one format only.
After an attempt ends the driver adopts once more and then never again, so a late write of an actor that was
given up for dead cannot reach the dataset. The folder's name starts with ``.tmp.<driver pid>.``: if the
driver itself dies, the next collect removes it as a temporary of a dead writer (``remove_untrusted``), and the
actors, which check the driver before every step and shard (``check_parent``), stop instead of recreating it.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.actors.actor import ActorTask
from pipeline.store.dataset import RolloutDataset
from pipeline.store.manifest import SHARDS_DIR, ShardRecord, StoreError, fsync_path, load_manifest
from pipeline.store.shards import TMP_PREFIX, record_shards


@dataclass
class Staging:
    """One actor attempt's staging dataset and what the driver has adopted from it so far."""

    root: Path  # the dataset the shards are adopted into
    task: ActorTask  # the task as the actor plays it: ``task.root`` is the staging folder
    adopted: set[tuple[str, str]] = field(default_factory=set)  # (shard id, format) moved into ``root``
    shard_ids: set[str] = field(default_factory=set)  # adopted shard ids, counted once whatever their formats
    covered: set[int] = field(default_factory=set)  # seed indices of the adopted shards
    episodes: int = 0
    frames: int = 0

    @property
    def folder(self) -> Path:
        return Path(self.task.root)

    def block(self) -> range:
        """The seed indices this attempt was asked to play."""
        return range(self.task.first_index, self.task.first_index + self.task.episodes)

    def missing(self) -> list[int]:
        """Seed indices of the block that no adopted shard holds: what a replacement must play."""
        return [i for i in self.block() if i not in self.covered]


def staging_name(actor: int, attempt: int) -> str:
    """``.tmp.<driver pid>.ray-a<actor>-r<attempt>``: a temporary of the driver, in the store's own sense."""
    return f"{TMP_PREFIX}{os.getpid()}.ray-a{actor}-r{attempt}"


def open_staging(ds: RolloutDataset, task: ActorTask, attempt: int) -> Staging:
    """Create the staging dataset of one attempt at ``task`` and return the task retargeted at it.

    The staging manifest gets the dataset's env id and schema and the task's env config, so ``play`` writes
    exactly the shards it would write into the dataset itself. ``parent_pid`` is cleared: a Ray actor is no
    child of the driver (Ray ends an actor whose driver is gone).
    """
    folder = (ds.root / SHARDS_DIR / staging_name(task.actor, attempt)).resolve()
    if folder.exists():
        shutil.rmtree(folder)  # an earlier attempt of ours with this number that never started
    RolloutDataset.open_for_append(folder, ds.manifest.env_id, task.env_config, ds.schema)
    return Staging(root=ds.root.resolve(), task=dataclasses.replace(task, root=str(folder), parent_pid=0))


def adopt(staging: Staging) -> int:
    """Move the shards the staging manifest lists in every format of the task, and that are not yet adopted,
    into the dataset; returns the number of episodes newly adopted (a shard stored in two formats counts once)."""
    before = staging.episodes
    by_id: dict[str, list[ShardRecord]] = {}
    for record in load_manifest(staging.folder).shards:
        by_id.setdefault(record.shard_id, []).append(record)
    for shard_id, records in sorted(by_id.items()):
        if shard_id in staging.shard_ids or {r.format for r in records} != set(staging.task.formats):
            continue
        _move_in(staging, records)
        staging.adopted.update((r.shard_id, r.format) for r in records)
        staging.shard_ids.add(shard_id)
        staging.episodes += records[0].episodes
        staging.frames += records[0].frames
        if records[0].seed_index_start >= 0:
            staging.covered.update(range(records[0].seed_index_start, records[0].seed_index_end))
    return staging.episodes - before


def _move_in(staging: Staging, records: list[ShardRecord]) -> None:
    """Rename one staged shard's formats to the same relative paths in the dataset, then record them there in
    one manifest update.

    Killed in between, the driver leaves unlisted shards, which no reader trusts and the next collect removes,
    exactly as a local actor killed between its renames and its manifest update would.
    """
    for record in records:
        source, target = staging.folder / record.path, staging.root / record.path
        if target.exists():
            raise StoreError(f"{target} already exists; two collections used the same seed range of {staging.root}")
        try:
            os.rename(source, target)
        except FileNotFoundError:
            raise StoreError(
                f"staged shard {source} is listed in its staging manifest but missing; is {staging.root} on "
                "storage that every node sees at the same path?"
            ) from None
    fsync_path(staging.root / SHARDS_DIR)
    record_shards(staging.root, records)


def discard(staging: Staging) -> None:
    """Delete the staging folder: whatever was not adopted (an open shard of a killed actor) is not trusted."""
    shutil.rmtree(staging.folder, ignore_errors=True)
