"""The rollout store: datasets of complete episodes in LeRobot v3 and MCAP shards, behind one manifest.

The one class most callers need is :class:`RolloutDataset`::

    ds = RolloutDataset.open("datasets/imagenav-random")
    for episode in ds.episodes(split="train", policy_version=3):    # complete episodes, one at a time
        episode.data["observation.images.rgb_0"]                     # (T, H, W, 3) uint8
        episode.meta["success"], episode.next_info("geodesic_distance")
    for batch in ds.batches(8, fields=[...], shuffle_buffer=64):     # padded (B, T, ...) + mask
        ...

Writing (actors): ``RolloutDataset.open_for_append(root, env_id, env_config, schema)``, then
``ds.new_shard(fmt, ShardInfo(...))``, ``add_episode`` and ``commit``. Checking and sharing:
:func:`validate_dataset`, :func:`export_lerobot`. See docs in each module for the on-disk layout.
"""

from pipeline.store.batches import EpisodeBatch, iter_batches
from pipeline.store.dataset import STORE_ROOT, RolloutDataset, covered_seed_indices, dataset_root
from pipeline.store.episode import Episode, EpisodeRecorder
from pipeline.store.export import export_lerobot
from pipeline.store.manifest import FORMATS, ShardRecord, StoreError
from pipeline.store.readers import read_shard
from pipeline.store.schema import Feature, Schema, build_schema, layout_for
from pipeline.store.shards import ShardInfo
from pipeline.store.validate import ValidationReport, validate_dataset

__all__ = [
    "FORMATS",
    "Episode",
    "EpisodeBatch",
    "EpisodeRecorder",
    "Feature",
    "RolloutDataset",
    "Schema",
    "ShardInfo",
    "STORE_ROOT",
    "ShardRecord",
    "StoreError",
    "ValidationReport",
    "build_schema",
    "covered_seed_indices",
    "dataset_root",
    "export_lerobot",
    "iter_batches",
    "layout_for",
    "read_shard",
    "validate_dataset",
]
