"""Pairs from the store: any two stored frames of one scene are a labelled pair, from their stored poses.

That holds within an episode and across episodes, whatever policy played them, so the labels grow with the
square of the frames and cost nothing. :class:`FrameBank` holds frames of stored datasets in memory, grouped by
scene, each episode's goal panorama among them (at its goal pose); :func:`scene_batch` draws a few frames of each
of a few scenes, and :func:`band_pairs` lists every ordered pair among them whose distance lies in the band: B
frames are encoded once and score up to B^2 pairs.

:func:`quarter_turn` turns frames by whole quarters, exactly: a panorama taken 90 degrees further
counter-clockwise is the same strip rolled by one view (tests/test_relpose.py renders both), so a stored frame
stands for four headings, and the oracle's habit of facing along its path leaves no bias in the labels.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.envs.angles import wrap_angle
from pipeline.errors import NavpipeError
from pipeline.relpose.geometry import angle_to_column, relative_pose, to_strip, yaw_to_shift
from pipeline.relpose.loss import PairTargets
from pipeline.store import RolloutDataset, dataset_root

VIEWS = tuple(f"observation.images.rgb_{k}" for k in range(4))
GOAL_VIEWS = tuple(f"observation.images.goal_{k}" for k in range(4))
POSE = "observation.state"  # the stored (x, y, yaw) of every frame


@dataclass
class FrameBank:
    """Frames in memory: strips (F, H, 4H, 3) uint8, poses (F, 3), the scene each belongs to (F,), and for each
    frame of an episode the index of that episode's goal frame (-1 for the goal frames themselves)."""

    strips: np.ndarray
    poses: np.ndarray
    scenes: np.ndarray
    goal_of: np.ndarray | None = None

    def __post_init__(self) -> None:
        order = np.argsort(self.scenes, kind="stable")
        bounds = np.flatnonzero(np.diff(self.scenes[order])) + 1
        self.by_scene = [g for g in np.split(order, bounds) if len(g) >= 2]  # frame indices of each scene

    def __len__(self) -> int:
        return len(self.poses)


def check_frame_datasets(roots: Sequence[str], resolution: int) -> None:
    """Refuse, from the manifests alone and before anything is written, a dataset that is missing, holds no
    ImageNav panoramas and poses, or was rendered at another resolution than the network reads."""
    for root in roots:
        ds = RolloutDataset.open(dataset_root(root))
        missing = [f for f in (*VIEWS, *GOAL_VIEWS, POSE) if f not in ds.schema.names]
        if missing:
            raise NavpipeError(f"dataset {root} stores no {missing}: relative pose needs ImageNav panoramas and poses")
        stored = int(ds.manifest.env_config.get("resolution", resolution))
        if stored != resolution:
            raise NavpipeError(
                f"dataset {root} holds {stored} px views but resolution={resolution}; pass resolution={stored} "
                "or a dataset rendered at that size"
            )


def load_frames(
    roots: Sequence[str], frame_stride: int = 1, max_episodes: int = 0, env_id: str | None = None
) -> FrameBank:
    """Every ``frame_stride``-th frame of the episodes of ``roots`` (the first ``max_episodes`` of each; 0: all),
    and each episode's goal panorama at its goal pose.

    A scene is (dataset config, split, scene id): frames of one apartment pair up across episodes and datasets."""
    strips, poses, scenes, goal_of, keys, total = [], [], [], [], {}, 0
    for root in roots:
        ds = RolloutDataset.open(dataset_root(root))
        if env_id is not None and ds.manifest.env_id != env_id:
            raise NavpipeError(f"dataset {root} holds {ds.manifest.env_id} episodes, not {env_id}; pass another")
        missing = [f for f in (*VIEWS, *GOAL_VIEWS, POSE) if f not in ds.schema.names]
        if missing:
            raise NavpipeError(f"dataset {root} stores no {missing}: relative pose needs ImageNav panoramas and poses")
        for n, ep in enumerate(ds.episodes(fields=[*VIEWS, *GOAL_VIEWS, POSE])):
            if max_episodes and n >= max_episodes:
                break
            index = np.arange(0, len(ep), frame_stride)
            views = np.stack([ep.data[v][index] for v in VIEWS], axis=1)  # (k, 4, H, W, 3)
            goal = np.stack([ep.data[v][0] for v in GOAL_VIEWS])[None]
            strips.append(to_strip(np.concatenate([views, goal])))
            poses.append(np.concatenate([ep.data[POSE][index], np.asarray(ep.meta["goal_pose"])[None]]))
            key = (ds.manifest.compat_hash, ep.meta["split"], int(ep.meta["scene_id"]))
            scenes.append(np.full(len(index) + 1, keys.setdefault(key, len(keys)), np.int64))
            goal_of.append(np.array([total + len(index)] * len(index) + [-1]))
            total += len(index) + 1
    if not strips:
        raise NavpipeError(f"no episodes in {list(roots)}: collect some first (navpipe collect --env imagenav)")
    return FrameBank(
        np.concatenate(strips), np.concatenate(poses).astype(np.float64), np.concatenate(scenes),
        np.concatenate(goal_of),
    )  # fmt: skip


def quarter_turn(strips: np.ndarray, poses: np.ndarray, turns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames turned ``turns`` quarters counter-clockwise: each strip rolled right by ``turns`` views and its yaw
    raised by ``turns * 90`` degrees."""
    view = strips.shape[-2] // 4
    out = np.empty_like(strips)
    for q in range(4):
        sel = turns % 4 == q
        out[sel] = np.roll(strips[sel], q * view, axis=-2)
    turned = poses.copy()
    turned[:, 2] = wrap_angle(poses[:, 2] + turns * np.pi / 2)
    return out, turned


def turned_bank(bank: FrameBank, seed: int) -> FrameBank:
    """The bank with every frame turned by a random whole number of quarters drawn from ``seed``."""
    strips, poses = quarter_turn(bank.strips, bank.poses, np.random.default_rng(seed).integers(4, size=len(bank)))
    return FrameBank(strips, poses, bank.scenes, bank.goal_of)


def scene_batch(bank: FrameBank, scenes: int, frames: int, rng: np.random.Generator) -> np.ndarray:
    """Frame indices: ``frames`` random frames (fewer if a scene has fewer) of each of ``scenes`` random scenes."""
    chosen = rng.choice(len(bank.by_scene), size=min(scenes, len(bank.by_scene)), replace=False)
    parts = [rng.choice(bank.by_scene[s], size=min(frames, len(bank.by_scene[s])), replace=False) for s in chosen]
    return np.concatenate(parts)


def band_pairs(bank: FrameBank, index: np.ndarray, band: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair (i, j), i != j, of positions in ``index`` of one scene whose distance is in ``band``."""
    scenes, xy = bank.scenes[index], bank.poses[index, :2]
    distance = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    ok = (scenes[:, None] == scenes[None]) & (distance >= band[0]) & (distance <= band[1])
    np.fill_diagonal(ok, False)
    i, j = np.nonzero(ok)
    return i, j


def pair_targets(poses_a: np.ndarray, poses_b: np.ndarray, columns: int) -> PairTargets:
    """Targets of pairs from their poses, in the network's bins (``columns`` feature columns)."""
    bearing, distance, yaw = relative_pose(poses_a, poses_b)
    return PairTargets(
        torch.as_tensor(angle_to_column(bearing, columns), dtype=torch.float32),
        torch.as_tensor(yaw_to_shift(yaw, columns), dtype=torch.float32),
        torch.as_tensor(distance, dtype=torch.float32),
    )


def goal_pairs(
    bank: FrameBank, count: int, band: tuple[float, float], seed: int, at_most: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` (frame, its episode's goal) pairs in ``band`` (``at_most``: or all there are), drawn once from
    ``seed``: the task's own pairs, the held-out evaluation set."""
    frames = np.flatnonzero(bank.goal_of >= 0)
    goals = bank.goal_of[frames]
    distance = np.linalg.norm(bank.poses[frames, :2] - bank.poses[goals, :2], axis=-1)
    ok = np.flatnonzero((distance >= band[0]) & (distance <= band[1]))
    if at_most:
        count = min(count, len(ok))
    if len(ok) < count:
        raise NavpipeError(
            f"only {len(ok)} held-out frames lie {band} m from their goal; widen the band or collect more"
        )
    pick = np.random.default_rng(seed).choice(ok, size=count, replace=False)
    return frames[pick], goals[pick]


def shuffled_partners(bank: FrameBank, a: np.ndarray, b: np.ndarray, seed: int) -> np.ndarray:
    """For the goal-shuffled control: each pair's B replaced by the B of another pair from another scene."""
    rng = np.random.default_rng(seed)
    out = b[rng.permutation(len(b))]
    for _ in range(100):
        clash = bank.scenes[out] == bank.scenes[a]
        if not clash.any():
            break
        out[clash] = b[rng.integers(len(b), size=int(clash.sum()))]
    return out
