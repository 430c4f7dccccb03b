"""Which of an iteration's episodes a rank reads, and the global episode list every rank agrees on.

Rank r of R owns the episodes at positions ``[r*N//R, (r+1)*N//R)`` of the iteration's shards taken in manifest
order (N comes from the manifest: nothing is read to count), and decodes only the shards that hold them, so the
ranks read disjoint parts of the iteration. Each rank then shares a stub of every episode it owns: its metadata
and its per-step fields other than observations (actions, info, rewards, log-probs; a few bytes a step). Every
rank sorts the same list into seed order, exactly as one process orders what it read (``Run.episodes_for``),
so the global minibatches of the PPO update are the same on every rank and the same as one process's; its own
episodes are full :class:`Episode` objects and the others' are :class:`EpisodeStub`.
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np

from pipeline.store import Episode, RolloutDataset
from pipeline.store.readers import read_record
from pipeline.training.ranks import Ranks


class EpisodeStub(Episode):
    """An episode another rank holds: metadata and non-observation fields, enough for counts and summaries."""


def stub(episode: Episode) -> EpisodeStub:
    """What the other ranks need of ``episode``: everything but its observations."""
    data = {k: np.ascontiguousarray(v) for k, v in episode.data.items() if not k.startswith("observation.")}
    return EpisodeStub(data=data, meta=episode.meta, shard=episode.shard)


def share(total: int, rank: int, world: int) -> range:
    """Positions ``rank`` owns of ``total`` episodes: contiguous, sizes differing by at most one."""
    return range(rank * total // world, (rank + 1) * total // world)


def read_share(
    datasets: list[RolloutDataset], versions: list[int], rank: int, world: int, fields: Collection[str] | None = None
) -> list[Episode]:
    """The episodes of ``versions`` in ``datasets`` that ``rank`` owns, verified and decoded as every read is.

    A shard that straddles two ranks' shares is decoded by both, each keeping its own episodes of it.
    """
    records = [(ds, record) for ds in datasets for record in ds.shards(policy_version=versions)]
    mine = share(sum(record.episodes for _, record in records), rank, world)
    out: list[Episode] = []
    start = 0
    for ds, record in records:
        span = range(start, start + record.episodes)
        start = span.stop
        if span.stop <= mine.start or span.start >= mine.stop:
            continue
        for offset, episode in enumerate(read_record(ds.root, record, ds.schema, fields)):
            if span.start + offset in mine:
                out.append(episode)
    return out


def seed_order(episode: Episode) -> tuple[int, int]:
    return int(episode.meta["seed"]), int(episode.meta["seed_index"])


def global_episodes(ranks: Ranks, local: list[Episode]) -> list[Episode]:
    """Every rank's episodes in seed order: this rank's own in full, the others' as stubs."""
    shared = ranks.gather([stub(ep) for ep in local])
    episodes = [ep for r, part in enumerate(shared) for ep in (local if r == ranks.rank else part)]
    return sorted(episodes, key=seed_order)
