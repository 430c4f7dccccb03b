"""Imitation from stored labels: behaviour cloning (BC) of the actions an oracle took in stored episodes.

The store makes this a data question: any dataset collected with ``--policy oracle`` holds, at every step, the
action of the privileged oracle (ImageNav's geodesic follower, IceMaze's adaptive hallway policy). BC minimises
the negative log-likelihood of those actions under the agent's own action distribution, over whole episodes, so
the recurrent state is recomputed from episode start exactly as in PPO and the same agent, encoder and weak
augmentation serve both (PIRLNav's recipe: clone first, then fine-tune with RL, ``TrainConfig.init_from``).

Episodes are streamed from the shards, never all held in memory: each iteration visits the shards of every named
dataset in an order drawn from (seed, iteration) and passes their episodes through a bounded shuffle buffer, so
an iteration is the same whether the run was resumed or not.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from pipeline.actors.collect import dataset_root
from pipeline.config import ConfigError
from pipeline.store import Episode, RolloutDataset
from pipeline.store.batches import shuffled


@dataclass(frozen=True)
class ImitationConfig:
    """Behaviour cloning from stored datasets (``algo: bc``)."""

    datasets: tuple[str, ...] = ()  # dataset folders (or bare names under datasets/) whose actions are the labels
    steps_per_iteration: int = 20  # gradient steps between two checkpoints
    batch_episodes: int = 8  # whole episodes per gradient step
    shuffle_buffer: int = 64  # episodes held for shuffling (bounded memory)
    # The stored field the agent imitates: "action" (what the behaviour policy did: an oracle's episodes), or
    # "info.oracle_action" (ImageNav's oracle label at every step, whatever policy acted: any episodes, DAgger's).
    label: str = "action"

    def __post_init__(self) -> None:
        for name in ("steps_per_iteration", "batch_episodes", "shuffle_buffer"):
            if getattr(self, name) < 1:
                raise ConfigError(f"imitation.{name}={getattr(self, name)} must be >= 1")
        if self.label not in ("action", "info.oracle_action"):
            raise ConfigError(f"imitation.label={self.label!r} must be 'action' or 'info.oracle_action'")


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


def open_label_datasets(paths: tuple[str, ...], env_id: str) -> list[RolloutDataset]:
    """The named datasets, each checked to hold episodes of ``env_id``."""
    if not paths:
        raise ConfigError("algo=bc needs imitation.datasets: one or more stored datasets of oracle episodes")
    out = []
    for path in paths:
        ds = RolloutDataset.open(dataset_root(path))
        if ds.manifest.env_id != env_id:
            raise ConfigError(f"imitation dataset {path} holds {ds.manifest.env_id} episodes, not {env_id}")
        if ds.counts()["episodes"] == 0:
            raise ConfigError(f"imitation dataset {path} holds no episodes; collect some with --policy oracle")
        out.append(ds)
    return out


def episode_stream(datasets: list[RolloutDataset], seed: tuple[int, ...], buffer: int) -> Iterator[Episode]:
    """Every stored episode of ``datasets`` once: shards in an order drawn from ``seed``, then a shuffle buffer."""
    shards = [(ds, record) for ds in datasets for record in ds.shards()]
    rng = np.random.default_rng(list(seed))

    def in_shard_order() -> Iterator[Episode]:
        for i in rng.permutation(len(shards)):
            ds, record = shards[i]
            yield from ds.episodes(shard_ids=[record.shard_id], format=record.format)

    return shuffled(in_shard_order(), buffer, int(rng.integers(2**31)))


def imitation_batches(
    datasets: list[RolloutDataset], cfg: ImitationConfig, seed: int, iteration: int
) -> Iterator[list[Episode]]:
    """Iteration ``iteration``'s ``steps_per_iteration`` groups of ``batch_episodes`` episodes. Its stream is drawn
    from (seed, iteration) alone, passing over the data as often as needed, so a resumed run sees the same."""

    def endless() -> Iterator[Episode]:
        for p in itertools.count():
            yield from episode_stream(datasets, (seed, iteration, p), cfg.shuffle_buffer)

    stream = endless()
    for _ in range(cfg.steps_per_iteration):
        yield with_labels([next(stream) for _ in range(cfg.batch_episodes)], cfg.label)
