"""Merge a dataset's shards into one LeRobot v3 dataset to share, with a Hugging Face dataset card.

Merging is lerobot's own ``aggregate_datasets``, so the result is exactly what lerobot would produce from the
same shards. Shards that exist only as MCAP are first rewritten as LeRobot shards through our LeRobot writer.
The per-episode metadata (``meta/navpipe_episodes.jsonl``) is concatenated with the episode indices the
aggregation assigned. The export is built in a temporary folder next to ``out`` and renamed at the end, so an
interrupted export leaves no half dataset under ``out``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import yaml

from pipeline.store.dataset import RolloutDataset
from pipeline.store.lerobot_writer import EPISODES_JSONL, LeRobotShardWriter
from pipeline.store.manifest import ShardRecord, StoreError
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


def export_lerobot(root: str | Path, out: str | Path, repo_id: str | None = None) -> Path:
    """Write ``out``: one LeRobot v3 dataset holding every committed episode of ``root``, plus README.md."""
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    ds = RolloutDataset.open(root)
    out = Path(out)
    repo_id = repo_id or f"navpipe/{Path(root).name}"
    if out.exists():
        raise StoreError(f"{out} already exists; export into a new folder")
    if not ds.shards():
        raise StoreError(f"{root} has no committed shards to export; collect some first")
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}.export-", dir=out.parent))
    try:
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
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out
