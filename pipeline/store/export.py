"""Merge a dataset's shards into one LeRobot v3 dataset to share, with a Hugging Face dataset card.

Merging is lerobot's own ``aggregate_datasets``, so the result is exactly what lerobot would produce from the
same shards. Shards that exist only as MCAP are first rewritten as LeRobot shards through our LeRobot writer.
The per-episode metadata (``meta/navpipe_episodes.jsonl``) is concatenated with the episode indices the
aggregation assigned. The export is built in a temporary folder next to ``out`` and renamed at the end, so an
interrupted export leaves no half dataset under ``out``. ``out`` may not lie inside a dataset, whose ``shards/``
the store owns (validate calls a stranger there a leftover and the next collect deletes it).
"""

from __future__ import annotations

import errno
import json
import shutil
import tempfile
from pathlib import Path

import yaml

from pipeline.store.dataset import RolloutDataset
from pipeline.store.lerobot_writer import EPISODES_JSONL, LeRobotShardWriter
from pipeline.store.manifest import ShardRecord, StoreError, is_dataset
from pipeline.store.readers import read_record, verified_shard

LICENSE = "apache-2.0"


def _lerobot_sources(ds: RolloutDataset, scratch: Path) -> list[tuple[ShardRecord, Path]]:
    """A LeRobot folder per shard id: the stored one, or one converted from the MCAP shard."""
    sources = []
    for record in ds.shards():
        path = verified_shard(ds.root, record)
        if record.format != "lerobot":
            converted = scratch / f"{record.shard_id}.lerobot"
            writer = LeRobotShardWriter(converted, ds.schema, repo_id=f"navpipe/{record.shard_id}")
            for episode in read_record(ds.root, record, ds.schema, verify=False):
                writer.add_episode(episode)
            writer.close()
            path = converted
        sources.append((record, path))
    return sources


def _merge_episode_meta(sources: list[tuple[ShardRecord, Path]], out: Path) -> None:
    """Concatenate per-shard episode metadata in aggregation order, renumbering ``episode_index``."""
    lines, offset = [], 0
    for record, path in sources:
        metas = [json.loads(line) for line in (path / EPISODES_JSONL).read_text().splitlines() if line.strip()]
        for meta in metas:
            meta.update(episode_index=offset + int(meta["episode_index"]), shard=record.shard_id)
            lines.append(json.dumps(meta, sort_keys=True))
        offset += len(metas)
    (out / EPISODES_JSONL).write_text("\n".join(lines) + "\n")


def _card_text(ds: RolloutDataset, repo_id: str, sources: list[tuple[ShardRecord, Path]]) -> str:
    m = ds.manifest
    policies = sorted({f"{r.policy} (version {r.policy_version})" for r, _ in sources})
    splits = sorted({r.split for r, _ in sources})
    seeds = sorted({r.seed for r, _ in sources})
    fields = "\n".join(f"- `{f.name}`: {f.dtype} {list(f.shape)}" for f in ds.schema.features)
    return (
        f"Rollouts of the `{m.env_id}` environment collected with navpipe (`navpipe collect`), exported with "
        f"`navpipe export`.\n\n"
        f"- **Episodes / frames:** {sum(r.episodes for r, _ in sources)} / {sum(r.frames for r, _ in sources)}\n"
        f"- **Shards merged:** {len(sources)} (with lerobot's `aggregate_datasets`)\n"
        f"- **Behaviour policies:** {', '.join(policies)}\n"
        f"- **Splits:** {', '.join(splits)}; **collection seeds:** {', '.join(map(str, seeds))}\n"
        f"- **Per-episode metadata** (scene, split, difficulty, start/goal pose, seeds, outcome): "
        f"`{EPISODES_JSONL}`, keyed by `episode_index`.\n\n"
        f"Load it with `LeRobotDataset({repo_id!r}, root=...)`. Frame `t` holds the observation the policy acted "
        f"on and the outcome of its action under `next.*`; the goal panorama is the same in every frame of an "
        f"episode.\n\nEnv config:\n\n```yaml\n{yaml.safe_dump(m.env_config, sort_keys=True)}```\n\n"
        f"Fields:\n\n{fields}\n"
    )


def _enclosing_dataset(out: Path) -> Path | None:
    """The dataset folder ``out`` would lie in (itself included), if any."""
    for folder in [out, *out.parents]:
        if is_dataset(folder):
            return folder
    return None


def _check_target(out: Path) -> None:
    """Refuse, before anything is written, an ``out`` that cannot become a new export of its own."""
    if out.exists() or out.is_symlink():
        raise StoreError(f"{out} already exists; export into a new folder")
    inside = _enclosing_dataset(out.resolve())
    if inside is not None:
        raise StoreError(
            f"{out} lies inside the dataset {inside}, whose folders the store owns (a later collect would delete "
            "the export); export to a folder outside any dataset"
        )
    parent = next((p for p in out.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise StoreError(f"{parent} is a file, so {out} cannot be created in it; export to a folder path")


def _write_error(out: Path, exc: OSError) -> StoreError:
    """An OSError of the export's writes as one line naming the problem and the fix."""
    fix = {
        errno.ENOSPC: "free space on that disk or export to another one",
        errno.EDQUOT: "free space on that disk or export to another one",
        errno.EACCES: "export to a folder you may write",
        errno.EPERM: "export to a folder you may write",
        errno.EROFS: "export to a folder on a writable disk",
        errno.ENAMETOOLONG: "pick a shorter export path",
    }.get(exc.errno, "check the export path and rerun")
    where = f" ({exc.filename})" if exc.filename else ""
    return StoreError(f"cannot write the export {out}: {exc.strerror or exc}{where}; {fix} (nothing was exported)")


def exported_counts(out: str | Path) -> dict[str, int]:
    """Episodes and frames an export holds (its own LeRobot info.json, not the source's count, which a
    collect may have grown during the export)."""
    info = json.loads((Path(out) / "meta" / "info.json").read_text())
    return {"episodes": int(info["total_episodes"]), "frames": int(info["total_frames"])}


def export_lerobot(root: str | Path, out: str | Path, repo_id: str | None = None) -> Path:
    """Write ``out``: one LeRobot v3 dataset holding every committed episode of ``root``, plus README.md."""
    ds = RolloutDataset.open(root)
    out = Path(out)
    repo_id = repo_id or f"navpipe/{Path(root).name}"
    if not ds.shards():
        raise StoreError(f"{root} has no committed shards to export; collect some first")
    try:
        _check_target(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        # A short prefix: the scratch folder's name must stay within NAME_MAX however long out's name is.
        scratch = Path(tempfile.mkdtemp(prefix=f".{out.name[:64]}.export-", dir=out.parent))
    except OSError as exc:
        raise _write_error(out, exc) from None
    try:
        _build_export(ds, scratch, out, repo_id)
    except OSError as exc:
        raise _write_error(out, exc) from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def _build_export(ds: RolloutDataset, scratch: Path, out: Path, repo_id: str) -> None:
    """Aggregate ``ds``'s shards into ``scratch`` and rename the result to ``out``."""
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    sources = _lerobot_sources(ds, scratch / "converted")
    staged = scratch / "dataset"
    aggregate_datasets(
        repo_ids=[f"navpipe/{r.shard_id}" for r, _ in sources],
        aggr_repo_id=repo_id,
        roots=[p for _, p in sources],
        aggr_root=staged,
    )
    _merge_episode_meta(sources, staged)
    info = LeRobotDatasetMetadata(repo_id, root=staged).info
    card = create_lerobot_dataset_card(
        tags=["navpipe", "navigation", ds.manifest.env_id.split("/")[-1]],
        dataset_info=info,
        license=LICENSE,
        repo_id=repo_id,
        dataset_description=_card_text(ds, repo_id, sources),
    )
    card.save(str(staged / "README.md"))
    staged.rename(out)
