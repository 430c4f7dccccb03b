"""Prove a dataset intact: manifest against files, checksums, schemas, counts, episode continuity.

Every problem becomes one line naming the shard (and file) and what is wrong, so ``navpipe validate`` can list
them all and exit non-zero. Leftovers of crashed collections (temporary shards, shards renamed but never
recorded) and holes in a seed's indices are warnings, not problems: no reader trusts the former, and the next
collect removes them and plays the missing indices. A shard that lacks one of the dataset's formats is a problem:
a reader of that format silently misses its episodes (the next collect replaces it).
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from pipeline.envs.imagenav.actions import NUM_ACTIONS
from pipeline.store.dataset import RolloutDataset, incomplete_shards, seed_holes
from pipeline.store.episode import Episode
from pipeline.store.manifest import ShardRecord, StoreError, checksums, shard_location
from pipeline.store.mcap_writer import SHARD_METADATA
from pipeline.store.readers import read_record
from pipeline.store.schema import Schema
from pipeline.store.shards import untrusted_entries


@dataclass
class ValidationReport:
    root: Path
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def render(self) -> str:
        """A human summary: counts, then SR/SPL by difficulty, then warnings and problems."""
        s = self.summary
        lines = [
            f"dataset {self.root}: env {s.get('env_id')}, {s.get('shards', 0)} shards "
            f"({', '.join(f'{k}: {v}' for k, v in s.get('formats', {}).items())}), "
            f"{s.get('episodes', 0)} episodes, {s.get('frames', 0)} frames",
        ]
        groups = s.get("by_difficulty", {})
        if groups:
            lines.append(f"{'difficulty':<12}{'episodes':>10}{'SR':>8}{'SPL':>8}")
            for name, g in groups.items():
                lines.append(f"{name:<12}{g['episodes']:>10}{g['success_rate']:>8.3f}{g['spl']:>8.3f}")
        lines += [f"warning: {w}" for w in self.warnings]
        lines += [f"problem: {p}" for p in self.problems]
        lines.append("OK" if self.ok else f"INVALID: {len(self.problems)} problem(s)")
        return "\n".join(lines)


def _check_files(root: Path, record: ShardRecord) -> list[str]:
    where = f"shard {record.path}"
    try:
        path = shard_location(root, record)
        if not path.exists():
            return [f"{where}: missing on disk (listed in the manifest); restore it or collect again"]
        actual = checksums(path)
    except StoreError as exc:
        return [str(exc)]
    problems = []
    for name, digest in sorted(record.files.items()):
        shown = record.path if name == "." else f"{record.path}/{name}"
        if name not in actual:
            problems.append(f"{where}: file {shown} is missing")
        elif actual[name] != digest:
            problems.append(f"{where}: {shown} fails its checksum (truncated or modified since it was committed)")
    for name in sorted(set(actual) - set(record.files)):
        problems.append(f"{where}: unexpected file {record.path}/{name} (not in the manifest)")
    return problems


def _same_feature(got: dict | None, spec: dict | None) -> bool:
    """Whether a LeRobot shard's feature has the dtype and shape of ``spec``."""
    return got is not None and spec is not None and (got["dtype"], list(got["shape"])) == (spec["dtype"], spec["shape"])


def _check_schema(root: Path, record: ShardRecord, schema: Schema) -> list[str]:
    path = root / record.path
    if record.format == "lerobot":
        info = json.loads((path / "meta" / "info.json").read_text())
        earlier = schema.lerobot_earlier_features()
        for name, spec in schema.lerobot_features().items():
            got = info["features"].get(name)
            if not any(_same_feature(got, form) for form in (spec, earlier.get(name))):
                return [f"shard {record.path}: feature {name} is {got}, the dataset schema says {spec}"]
        return []
    with open(path, "rb") as f:
        metadata = [m for m in make_reader(f).iter_metadata() if m.name == SHARD_METADATA]
    if not metadata:
        return [f"shard {record.path}: no {SHARD_METADATA} metadata record; not a navpipe MCAP shard"]
    if json.loads(metadata[0].metadata["schema"]) != schema.to_dict():
        return [f"shard {record.path}: its schema differs from the dataset's (written by another env or version)"]
    return []


def _check_episode(record: ShardRecord, index: int, ep: Episode) -> list[str]:
    where = f"shard {record.path} episode {index}"
    steps = len(ep)
    done = ep.data["next.done"].reshape(-1) if "next.done" in ep.data else None
    problems = []
    for name, array in ep.data.items():
        if array.shape[0] != steps:
            problems.append(f"{where}: {name} has {array.shape[0]} frames, the metadata says {steps}")
    if done is not None and (not done[-1] or done[:-1].any()):
        problems.append(f"{where}: done flags are not set exactly on the last frame (a partial episode)")
    labels = ep.data.get("info.oracle_action")
    if labels is not None and not np.isin(labels, range(NUM_ACTIONS)).all():
        problems.append(f"{where}: info.oracle_action holds values outside the {NUM_ACTIONS} ImageNav actions")
    return problems


def _check_content(root: Path, record: ShardRecord, schema: Schema, metas: list[dict]) -> list[str]:
    """Decode every episode (the reader compares counts with the record); problems of continuity per episode."""
    problems: list[str] = []
    try:
        for index, ep in enumerate(read_record(root, record, schema, verify=False)):  # files were checked
            problems += _check_episode(record, index, ep)
            metas.append(ep.meta)
    except StoreError as exc:
        return [str(exc)]
    return problems


def _check_duplicates(records: list[ShardRecord], metas: dict[tuple[str, str], list[dict]]) -> list[str]:
    """Two shards of one format holding the same seed indices or episode ids: the same episodes stored twice."""
    problems = []
    for fmt in sorted({r.format for r in records}):
        mine = sorted((r for r in records if r.format == fmt), key=lambda r: (r.seed, r.seed_index_start))
        seeded = [r for r in mine if r.seed_index_start >= 0]  # unseeded episodes (probe renders) store -1
        for a, b in zip(seeded, seeded[1:], strict=False):
            if a.seed == b.seed and b.seed_index_start < a.seed_index_end:
                problems.append(
                    f"shards {a.shard_id} and {b.shard_id} ({fmt}) both hold seed {a.seed} episode indices from "
                    f"{b.seed_index_start}: the same episodes were collected twice; remove one shard's record"
                )
        owners: dict[str, list[str]] = defaultdict(list)
        for r in mine:
            for meta in metas.get((r.shard_id, fmt), []):
                if meta.get("episode_id") is not None:  # IceMaze episodes have none: their seed indices count
                    owners[str(meta["episode_id"])].append(r.shard_id)
        problems += [
            f"episode id {episode_id} ({fmt}) is stored {len(shards)} times, in {', '.join(sorted(shards))}"
            for episode_id, shards in sorted(owners.items())
            if len(shards) > 1
        ]
    return problems


def _check_formats(ds: RolloutDataset) -> list[str]:
    """Shards listed in only some of the dataset's formats (a collect killed between their formats' commits)."""
    episodes = {r.shard_id: r.episodes for r in ds.manifest.shards}
    return [
        f"shard {shard_id} is not stored as {', '.join(missing)} (a collect was killed between its formats' "
        f"commits): reading {', '.join(missing)} misses its {episodes[shard_id]} episodes; the next collect of "
        "its seed replaces it"
        for shard_id, missing in incomplete_shards(ds).items()
    ]


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """(first, last) of each run of consecutive values in sorted ``indices``."""
    runs: list[list[int]] = []
    for i in indices:
        if runs and runs[-1][1] + 1 == i:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return [(a, b) for a, b in runs]


def _hole_warnings(ds: RolloutDataset) -> list[str]:
    """Seed indices below a seed's highest stored one that no shard holds, as runs ``a..b``."""
    warnings = []
    for seed in sorted({r.seed for r in ds.manifest.shards}):
        holes = seed_holes(ds, seed)
        if holes:
            runs = ", ".join(f"{a}..{b}" if b > a else str(a) for a, b in _runs(holes))
            warnings.append(
                f"seed {seed} has no episodes for indices {runs} (below its highest stored index): a collection "
                "stopped early, or one began at a later first_index; the next collect without first_index plays "
                "them first"
            )
    return warnings


def _summary(ds: RolloutDataset, metas_by_format: dict[str, list[dict]], chosen: list[ShardRecord]) -> dict:
    chosen_ids = {(s.shard_id, s.format) for s in chosen}
    metas = [m for (sid, fmt), ms in metas_by_format.items() if (sid, fmt) in chosen_ids for m in ms]
    key = ds.schema.difficulty_key
    groups: dict[str, list[dict]] = defaultdict(list)
    if key:
        for m in metas:
            groups[str(m.get(key))].append(m)
            groups["all"].append(m)
    by_difficulty = {
        name: {
            "episodes": len(ms),
            "success_rate": float(np.mean([bool(m.get("success")) for m in ms])),
            "spl": float(np.mean([float(m.get("spl", 0.0)) for m in ms])),
        }
        for name, ms in sorted(groups.items(), key=lambda kv: (kv[0] == "all", kv[0]))
    }
    formats: dict[str, int] = defaultdict(int)
    for s in ds.manifest.shards:
        formats[s.format] += 1
    return {
        "env_id": ds.manifest.env_id,
        "shards": len(chosen),
        "formats": dict(formats),
        "episodes": sum(s.episodes for s in chosen),
        "frames": sum(s.frames for s in chosen),
        "by_difficulty": by_difficulty,
    }


def validate_dataset(root: str | Path) -> ValidationReport:
    """Check everything the manifest promises; the report lists each problem found (``ok`` if none)."""
    root = Path(root)
    report = ValidationReport(root=root)
    try:
        ds = RolloutDataset.open(root)
    except StoreError as exc:
        report.problems.append(str(exc))
        return report
    metas: dict[tuple[str, str], list[dict]] = {}
    for record in sorted(ds.manifest.shards, key=lambda s: (s.shard_id, s.format)):
        problems = _check_files(root, record)
        if not problems:
            problems = _check_schema(root, record, ds.schema)
        if not problems:
            metas[(record.shard_id, record.format)] = []
            problems = _check_content(root, record, ds.schema, metas[(record.shard_id, record.format)])
        report.problems += problems
    by_id: dict[str, list[ShardRecord]] = defaultdict(list)
    for record in ds.manifest.shards:
        by_id[record.shard_id].append(record)
    for shard_id, records in sorted(by_id.items()):
        if len({(r.episodes, r.frames) for r in records}) > 1:
            report.problems.append(f"shard {shard_id}: its formats disagree on episode/frame counts")
    report.problems += _check_duplicates(ds.manifest.shards, metas)
    report.problems += _check_formats(ds)
    report.warnings += _hole_warnings(ds)
    report.warnings += [
        f"{p.relative_to(root)} is left over from an interrupted collection; no reader uses it, "
        "the next collect removes it"
        for p in untrusted_entries(root)
    ]
    report.summary = _summary(ds, {k: v for k, v in metas.items()}, ds.shards())
    return report
