"""Batches of whole episodes, padded to a common length, for recurrent training.

The learner's minibatches are sets of complete episodes (hidden states are recomputed from episode start,
docs/ARCHITECTURE.md section 5), so a batch is ``B`` episodes padded with zeros to the longest one, plus a mask. Fields
that are constant within an episode (the goal panorama) are not padded over time: they come once per episode in
:attr:`EpisodeBatch.constants`, because the learner encodes the goal once per episode and a padded
``(B, T, 4, 64, 64, 3)`` copy of it would cost hundreds of MB for nothing.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.store.episode import Episode


@dataclass
class EpisodeBatch:
    """``data[name]``: ``(B, T, *shape)`` zero-padded; ``mask``: ``(B, T)`` True on real steps.

    ``constants[name]``: ``(B, *shape)`` for per-episode-constant fields; ``lengths``: ``(B,)`` steps per episode;
    ``meta``: the per-episode metadata dicts; ``shards``: the shard each episode came from.
    """

    data: dict[str, np.ndarray]
    constants: dict[str, np.ndarray]
    mask: np.ndarray
    lengths: np.ndarray
    meta: list[dict[str, Any]]
    shards: list[str]

    def __len__(self) -> int:
        return len(self.lengths)

    @property
    def frames(self) -> int:
        return int(self.lengths.sum())


def _is_constant(array: np.ndarray) -> bool:
    """A broadcast view over time (stride 0 on axis 0) is how readers mark a per-episode constant."""
    return array.ndim > 0 and array.strides[0] == 0


def collate(episodes: list[Episode], pad_to: int | None = None) -> EpisodeBatch:
    """Pad a list of episodes into one batch (``pad_to`` fixes T, e.g. for a static-shape model)."""
    lengths = np.array([len(ep) for ep in episodes], dtype=np.int64)
    steps = int(pad_to or lengths.max())
    if steps < lengths.max():
        raise ValueError(f"pad_to={pad_to} is shorter than the longest episode ({lengths.max()} steps)")
    mask = np.arange(steps)[None, :] < lengths[:, None]
    data: dict[str, np.ndarray] = {}
    constants: dict[str, np.ndarray] = {}
    for name, first in episodes[0].data.items():
        if _is_constant(first):
            constants[name] = np.stack([ep.data[name][0] for ep in episodes])
            continue
        out = np.zeros((len(episodes), steps, *first.shape[1:]), dtype=first.dtype)
        for i, ep in enumerate(episodes):
            out[i, : len(ep)] = ep.data[name]
        data[name] = out
    return EpisodeBatch(
        data=data,
        constants=constants,
        mask=mask,
        lengths=lengths,
        meta=[ep.meta for ep in episodes],
        shards=[ep.shard for ep in episodes],
    )


def shuffled(episodes: Iterable[Episode], buffer: int, seed: int) -> Iterator[Episode]:
    """Shuffle a stream through a bounded buffer of ``buffer`` episodes (memory stays bounded)."""
    rng = np.random.default_rng(seed)
    pool: list[Episode] = []
    for ep in episodes:
        pool.append(ep)
        if len(pool) >= buffer:
            yield pool.pop(int(rng.integers(len(pool))))
    while pool:
        yield pool.pop(int(rng.integers(len(pool))))


def iter_batches(
    episodes: Iterable[Episode],
    batch_size: int,
    *,
    pad_to: int | None = None,
    drop_last: bool = False,
    shuffle_buffer: int = 0,
    seed: int = 0,
) -> Iterator[EpisodeBatch]:
    """Group a stream of episodes into padded batches of ``batch_size`` episodes."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    if shuffle_buffer > 1:
        episodes = shuffled(episodes, shuffle_buffer, seed)
    group: list[Episode] = []
    for ep in episodes:
        group.append(ep)
        if len(group) == batch_size:
            yield collate(group, pad_to)
            group = []
    if group and not drop_last:
        yield collate(group, pad_to)
