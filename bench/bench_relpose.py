"""Relative-pose training speed: pairs per second of one gradient step, for the all-pairs batch (B frames of a few
scenes encoded once, every in-band pair among them scored) against one pair per sample (each pair's two frames
encoded for it), with glibc's default allocator against the freed blocks kept (``pipeline.allocator``, what
``navpipe relpose`` runs with), and what rendering fresh pairs on the fly would cost instead of reading stored
frames.

  MUJOCO_GL=egl .venv/bin/python bench/bench_relpose.py --dataset datasets/imagenav_oracle_test
  MUJOCO_GL=egl .venv/bin/python bench/bench_relpose.py --threads 1 --steps 3

Prints a markdown table: pairs per step, seconds per step (median of ``--steps``), pairs/s.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from pipeline.allocator import keep_freed_blocks
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import Scene, load_apartment
from pipeline.envs.render_agreement import random_poses
from pipeline.relpose.pairs import FrameBank, load_frames, scene_batch
from pipeline.training.relpose import RelPoseConfig, batch_loss


def step_seconds(cfg: RelPoseConfig, bank: FrameBank, steps: int, one_pair_per_sample: int = 0) -> tuple[int, float]:
    """(pairs per step, median seconds per step) of ``steps`` optimiser steps."""
    net = cfg.network()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.learning_rate)
    rng = np.random.default_rng(0)
    times, pairs = [], 0
    for _ in range(steps + 1):  # the first step warms up
        t0 = time.perf_counter()
        if one_pair_per_sample:
            # Each sample: one pair, its two frames encoded for it alone (frames of one scene, one pair each).
            index = np.concatenate([scene_batch(bank, 1, 2, rng) for _ in range(one_pair_per_sample)])
            loss, pairs = _pairs_one_by_one(net, bank, index, cfg, rng)
        else:
            index = scene_batch(bank, cfg.scenes_per_batch, cfg.frames_per_scene, rng)
            loss, pairs, _ = batch_loss(net, bank, index, cfg, rng)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return pairs, statistics.median(times[1:])


def _pairs_one_by_one(net, bank: FrameBank, index: np.ndarray, cfg: RelPoseConfig, rng) -> tuple[torch.Tensor, int]:
    """The loss of the pairs (index[2k], index[2k+1]): a batch of 2P encodings for P pairs."""
    from pipeline.relpose.loss import relpose_loss
    from pipeline.relpose.pairs import pair_targets, quarter_turn

    strips, poses = quarter_turn(bank.strips[index], bank.poses[index], rng.integers(4, size=len(index)))
    feats = net.encode(torch.from_numpy(strips))
    logits = net.pair_logits(feats[0::2], feats[1::2])
    loss, _ = relpose_loss(logits, pair_targets(poses[0::2], poses[1::2], net.columns), net.max_distance)
    return loss, len(index) // 2


def render_rate(frames: int = 64) -> float:
    """Panoramas per second from the GL renderer (64 px, 4 views) in one scene: the price of a fresh frame."""
    cfg = ImageNavConfig(resolution=64, geom_detail="low")
    scene = Scene(0, load_apartment(cfg.scene_seed, 0, cfg.layout), cfg)
    poses = random_poses(scene.navigable, scene.apartment.cell_size, frames, np.random.default_rng(0))
    scene.render_poses(poses[:4], cfg.eye_height)
    t0 = time.perf_counter()
    scene.render_poses(poses, cfg.eye_height)
    scene.close()
    return frames / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="datasets/imagenav_oracle_test")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bank = load_frames([args.dataset], frame_stride=1)
    base = RelPoseConfig(datasets=(args.dataset,), eval_dataset=args.dataset)
    rows = []
    shipped = RelPoseConfig(**{**base.__dict__, "scenes_per_batch": 8, "frames_per_scene": 24})
    pairs, sec = step_seconds(shipped, bank, args.steps)  # before keep_freed_blocks: glibc's default allocator
    rows.append(("all pairs: 8 scenes x 24 frames, glibc's default allocator", pairs, sec))
    keep_freed_blocks()  # what navpipe relpose does; process-wide, so every row below has it
    pairs, sec = step_seconds(base, bank, args.steps, one_pair_per_sample=192)
    rows.append(("one pair per sample, 192 pairs (384 encodings)", pairs, sec))
    for scenes, frames in ((12, 16), (8, 24), (6, 32), (4, 48)):
        cfg = RelPoseConfig(**{**base.__dict__, "scenes_per_batch": scenes, "frames_per_scene": frames})
        pairs, sec = step_seconds(cfg, bank, args.steps)
        rows.append((f"all pairs: {scenes} scenes x {frames} frames ({scenes * frames} encodings)", pairs, sec))
    print(f"threads {args.threads}, median of {args.steps} steps\n")
    print("| batch | pairs / step | s / step | pairs/s |\n|---|---:|---:|---:|")
    for name, pairs, sec in rows:
        print(f"| {name} | {pairs} | {sec:.2f} | {pairs / sec:.0f} |")
    fps = render_rate()
    print(f"\nrendering fresh panoramas (GL, 64 px, geom_detail low): {fps:.0f} panoramas/s on one core, so one "
          f"pair per sample rendered fresh is at most {fps / 2:.0f} pairs/s before any learning")  # fmt: skip


if __name__ == "__main__":
    main()
