"""Imitation from stored labels: behaviour cloning (BC) of the actions an oracle took in stored episodes.

The store makes this a data question: any dataset collected with ``--policy oracle`` holds, at every step, the
action of the privileged oracle (ImageNav's geodesic follower, IceMaze's adaptive hallway policy). BC minimises
the negative log-likelihood of those actions under the agent's own action distribution, over whole episodes, so
the recurrent state is recomputed from episode start exactly as in PPO and the same agent, encoder and weak
augmentation serve both (PIRLNav's recipe: clone first, then fine-tune with RL, ``TrainConfig.init_from``).

Episodes are streamed from the shards, never all held in memory: each iteration visits the shards of every named
dataset in an order drawn from (seed, iteration) and passes their episodes through a bounded shuffle buffer, so
an iteration is the same whether the run was resumed or not.

More learning per stored frame, each a config field:

- ``frames_per_episode``: a batch takes that many random frames of each episode instead of all of them (for a
  feed-forward agent, ``model.memory: none``, whose frames are independent samples): more episodes, scenes and
  goals per gradient step for the same compute;
- ``aux_weight``: also regress the goal's distance and bearing in the agent frame, stored at every step
  (``info.goal_distance``, ``info.goal_bearing``), with the agent's ``aux_head``;
- ``pairs_per_episode``: pairs of stored panoramas of one episode (so of one scene), the second standing in for
  the goal, labelled with their relative distance and bearing from the stored poses: unlimited pairs from the
  stored frames. They train the distance/bearing head only; with ``action_weight: 0`` a run is a pure pair
  pretraining of the encoder, which ``init_from`` then hands to behaviour cloning.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.algos.configs import ImitationConfig
from pipeline.config import ConfigError
from pipeline.envs.imagenav.oracle import goal_in_agent_frame
from pipeline.errors import NavpipeError
from pipeline.store import Episode, RolloutDataset, dataset_root
from pipeline.store.batches import shuffled
from pipeline.store.manifest import ShardRecord


def with_prev_actions(episodes: list[Episode]) -> list[Episode]:
    """The episodes with ``prev_action``: the action the behaviour policy took before each step (-1 at the first),
    added before labels replace the actions and before frames are drawn apart from their episode."""
    out = []
    for ep in episodes:
        action = ep.data["action"]
        if action.size != len(ep) or not np.issubdtype(action.dtype, np.integer):
            out.append(ep)  # continuous commands (IceMaze): no previous-action input exists for them
            continue
        acted = action.reshape(len(ep)).astype(np.int64)
        prev = np.concatenate([[-1], acted[:-1]]).reshape(len(ep), 1)
        out.append(dataclasses.replace(ep, data={**ep.data, "prev_action": prev}))
    return out


def with_labels(episodes: list[Episode], label: str) -> list[Episode]:
    """The episodes with ``label``'s values in place of the stored actions (the learner imitates ``action``)."""
    if label == "action":
        return episodes
    missing = [ep.shard for ep in episodes if label not in ep.data]
    if missing:
        raise ConfigError(f"imitation.label={label}: episodes of shard {missing[0]} store no such field")
    return [
        dataclasses.replace(
            ep,
            data={**ep.data, "action": ep.data[label].reshape(ep.data["action"].shape).astype(ep.data["action"].dtype)},
        )
        for ep in episodes
    ]


GOAL_LABELS = ("info.goal_distance", "info.goal_bearing")
POSE = "observation.state"  # the stored (x, y, yaw) of every frame (schema: ``state_info="pose"``)


def _replace_frames(ep: Episode, index: np.ndarray, data: dict[str, np.ndarray] | None = None) -> Episode:
    """The episode cut to frames ``index`` (per-episode constants stay broadcast views), fields ``data`` set."""
    k = len(index)
    out = {
        name: np.broadcast_to(value[0], (k, *value.shape[1:])) if value.strides[0] == 0 else value[index]
        for name, value in ep.data.items()
    }
    return dataclasses.replace(ep, data={**out, **(data or {})}, meta={**ep.meta, "steps": k})


def subsample_frames(episodes: list[Episode], k: int, rng: np.random.Generator) -> list[Episode]:
    """``k`` distinct random frames of each episode, in time order (all of a shorter one)."""
    return [
        ep if len(ep) <= k else _replace_frames(ep, np.sort(rng.choice(len(ep), k, replace=False))) for ep in episodes
    ]


def relative_goal(poses: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance and bearing (radians, counter-clockwise from each heading) of ``target`` (x, y) from ``poses``
    (N, 3): the env's own ``goal_in_agent_frame``, which ``info.goal_distance`` / ``info.goal_bearing`` store."""
    distance, bearing = np.array([goal_in_agent_frame(pose, target) for pose in poses]).reshape(-1, 2).T
    return distance, bearing


def panorama_pairs(episodes: list[Episode], k: int, views: tuple[str, ...], rng: np.random.Generator) -> list[Episode]:
    """Per episode, ``k`` frames whose goal is the panorama of one other random frame ``b`` of the same episode,
    labelled with ``b``'s distance and bearing from each frame's stored pose."""
    out = []
    for ep in episodes:
        b = int(rng.integers(len(ep)))
        index = np.sort(rng.choice(len(ep), min(k, len(ep)), replace=False))
        poses = ep.data[POSE][index].astype(np.float64)
        distance, bearing = relative_goal(poses, ep.data[POSE][b].astype(np.float64))
        shape = ep.data[GOAL_LABELS[0]].shape[1:]
        goal = {
            name.replace(".rgb_", ".goal_"): np.broadcast_to(ep.data[name][b], (len(index), *ep.data[name].shape[1:]))
            for name in views
        }
        labels = {
            GOAL_LABELS[0]: distance.astype(np.float32).reshape(-1, *shape),
            GOAL_LABELS[1]: bearing.astype(np.float32).reshape(-1, *shape),
        }
        out.append(_replace_frames(ep, index, {**goal, **labels}))
    return out


def validation_episodes(cfg: ImitationConfig, env_id: str) -> list[Episode]:
    """The first ``validation_episodes`` stored episodes of ``validation_dataset`` in seed order, labelled."""
    if not cfg.validation_dataset:
        return []
    (ds,) = open_label_datasets((cfg.validation_dataset,), env_id)
    episodes = sorted(ds.episodes(), key=lambda ep: (int(ep.meta["seed"]), int(ep.meta["seed_index"])))
    return with_labels(with_prev_actions(episodes[: cfg.validation_episodes]), cfg.label)


def open_label_datasets(paths: tuple[str, ...], env_id: str, image_size: int | None = None) -> list[RolloutDataset]:
    """The named datasets, each checked to hold episodes of ``env_id`` (rendered at ``image_size`` px, when
    given), so a dataset that cannot train the agent is refused before the run writes or collects anything."""
    if not paths:
        raise ConfigError("algo=bc needs imitation.datasets: one or more stored datasets of oracle episodes")
    out = []
    for path in paths:
        ds = RolloutDataset.open(dataset_root(path))
        if ds.manifest.env_id != env_id:
            raise ConfigError(f"imitation dataset {path} holds {ds.manifest.env_id} episodes, not {env_id}")
        if ds.counts()["episodes"] == 0:
            raise ConfigError(f"imitation dataset {path} holds no episodes; collect some with --policy oracle")
        stored = ds.manifest.env_config.get("resolution")
        if image_size is not None and stored is not None and int(stored) != int(image_size):
            raise ConfigError(
                f"imitation dataset {path} holds {stored} px views, but the agent takes {image_size} px: collect "
                f"it again with resolution={image_size}, or train with env_config.resolution={stored}"
            )
        out.append(ds)
    return out


LabelShard = tuple[RolloutDataset, ShardRecord]


def label_shards(datasets: list[RolloutDataset], max_episodes: int = 0) -> list[LabelShard]:
    """The shards imitation reads, in (dataset, shard id) order: all of them, or the first whole shards whose
    episodes add up to at most ``max_episodes`` (the same shards in every run and iteration)."""
    out: list[LabelShard] = []
    total = 0
    for ds in datasets:
        for record in sorted(ds.shards(), key=lambda r: r.shard_id):
            if max_episodes and total + record.episodes > max_episodes:
                break
            out.append((ds, record))
            total += record.episodes
    if max_episodes and not out:
        first = min(r.episodes for ds in datasets for r in ds.shards())
        raise ConfigError(
            f"imitation.max_episodes={max_episodes} is smaller than any whole shard ({first} episodes): raise it"
        )
    return out


FROZEN_SHARDS = "imitation_shards.json"  # in the run folder: the labelled shards a run learns from, fixed at start


def _shard_entry(ds: RolloutDataset, record: ShardRecord) -> dict:
    """What identifies a shard for good: where it is, and its files' checksums (a rewrite changes them)."""
    return {
        "dataset": str(ds.root),
        "shard_id": record.shard_id,
        "format": record.format,
        "episodes": record.episodes,
        "frames": record.frames,
        "files": dict(record.files),
    }


def save_frozen_shards(path: Path, shards: list[LabelShard]) -> None:
    """Record ``shards`` at ``path`` atomically, so a resume reads these and not what the datasets hold later."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump([_shard_entry(ds, record) for ds, record in shards], f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_frozen_shards(path: Path, datasets: list[RolloutDataset]) -> list[LabelShard]:
    """The shards ``path`` records, found in ``datasets`` as they are now; one gone or rewritten since the run
    started is refused, since the run would no longer learn from what it learned from before."""
    by_root = {str(ds.root): ds for ds in datasets}
    out: list[LabelShard] = []
    for entry in json.loads(path.read_text()):
        name = f"shard {entry['shard_id']} ({entry['format']}) of imitation dataset {entry['dataset']}"
        ds = by_root.get(entry["dataset"])
        if ds is None:
            raise NavpipeError(
                f"{name} is one this run learns from, but the dataset is no longer in imitation.datasets: "
                "restore the run's config.yaml, or start a new run"
            )
        record = next((r for r in ds.shards() if (r.shard_id, r.format) == (entry["shard_id"], entry["format"])), None)
        if record is None or _shard_entry(ds, record) != entry:
            state = "is gone" if record is None else "has changed"
            raise NavpipeError(
                f"{name} {state} since this run started, so the run cannot resume exactly: restore that shard, "
                "or start a new run"
            )
        out.append((ds, record))
    return out


def labelled_frames(shards: list[LabelShard]) -> int:
    """Frames stored in ``shards``: the size of the labelled set a run reads."""
    return sum(record.frames for _, record in shards)


def episode_stream(shards: list[LabelShard], seed: tuple[int, ...], buffer: int) -> Iterator[Episode]:
    """Every episode of ``shards`` once: the shards in an order drawn from ``seed``, then a shuffle buffer."""
    rng = np.random.default_rng(list(seed))

    def in_shard_order() -> Iterator[Episode]:
        for i in rng.permutation(len(shards)):
            ds, record = shards[i]
            yield from ds.episodes(shard_ids=[record.shard_id], format=record.format)

    return shuffled(in_shard_order(), buffer, int(rng.integers(2**31)))


class EpisodeCache:
    """Decoded episodes of labelled datasets, kept in memory shard by shard (``imitation.in_memory``).

    ``refresh`` decodes the shards committed since the last call (DAgger's aggregate grows every iteration);
    ``episodes`` lists them in a fixed order (dataset, shard id), so draws from it depend on the seed alone."""

    def __init__(self) -> None:
        self._shards: dict[tuple[str, str], list[Episode]] = {}

    def refresh(self, shards: list[LabelShard]) -> None:
        for ds, record in shards:
            key = (str(ds.root), record.shard_id)
            if key not in self._shards:
                self._shards[key] = list(ds.episodes(shard_ids=[record.shard_id], format=record.format))

    def episodes(self) -> list[Episode]:
        return [ep for key in sorted(self._shards) for ep in self._shards[key]]


def cached_stream(pool: list[Episode], rng: np.random.Generator) -> Iterator[Episode]:
    """Passes over ``pool``, each in a fresh random order."""
    while True:
        for i in rng.permutation(len(pool)):
            yield pool[i]


@dataclass
class ImitationBatch:
    """One gradient step's data: labelled episodes (or frames of them), and panorama pairs (maybe none)."""

    episodes: list[Episode]
    pairs: list[Episode]


def imitation_batches(
    datasets: list[RolloutDataset],
    cfg: ImitationConfig,
    seed: int,
    iteration: int,
    views: tuple[str, ...] = (),
    cache: EpisodeCache | None = None,
) -> Iterator[ImitationBatch]:
    """``shard_batches`` over the shards of ``datasets`` that ``imitation.max_episodes`` allows
    (``label_shards``)."""
    return shard_batches(label_shards(datasets, cfg.max_episodes), cfg, seed, iteration, views, cache)


def shard_batches(
    shards: list[LabelShard],
    cfg: ImitationConfig,
    seed: int,
    iteration: int,
    views: tuple[str, ...] = (),
    cache: EpisodeCache | None = None,
) -> Iterator[ImitationBatch]:
    """Iteration ``iteration``'s ``steps_per_iteration`` batches of ``batch_episodes`` episodes of ``shards``.
    Its stream and draws come from (seed, iteration) alone, passing over the data as often as needed, so a
    resumed run given the same shards sees the same. ``views`` names the stored panorama fields that pairs take
    their goals from; with a ``cache`` the episodes come from memory (refreshed with new shards first) instead
    of the shards."""

    def endless() -> Iterator[Episode]:
        for p in itertools.count():
            yield from episode_stream(shards, (seed, iteration, p), cfg.shuffle_buffer)

    rng = np.random.default_rng([seed, iteration, 7])
    if cache is not None:
        cache.refresh(shards)
        stream = cached_stream(cache.episodes(), np.random.default_rng([seed, iteration, 8]))
    else:
        stream = endless()
    for _ in range(cfg.steps_per_iteration):
        episodes = with_labels(with_prev_actions([next(stream) for _ in range(cfg.batch_episodes)]), cfg.label)
        pairs = panorama_pairs(episodes, cfg.pairs_per_episode, views, rng) if cfg.pairs_per_episode else []
        if cfg.frames_per_episode:
            episodes = subsample_frames(episodes, cfg.frames_per_episode, rng)
        yield ImitationBatch(episodes, pairs)
