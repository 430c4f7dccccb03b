"""Behaviour-cloning benchmark: labelled frames/s from the shards against the same from memory.

One stored dataset of ImageNav oracle episodes (``--dataset``, or a fresh one of ``--episodes`` CPU-scale EASY
episodes collected into a temporary folder) feeds every case. A case is ``--steps`` gradient steps of
``Learner.imitation_step`` on ``imitation_batches`` of one config:

- ``shards``: the batches stream from the shards (``imitation.in_memory: false``): each step decodes its
  episodes through the shuffle buffer;
- ``memory``: the same config with every episode decoded once into an ``EpisodeCache`` (its load time is given
  apart; it is paid once per run).

For each, the table gives the seconds per step spent producing the batch (reading, decoding, frame draws,
pairs) and learning on it, and labelled frames/s over both. Frames count the labelled frames the action loss
sees (pair frames are extra work, not counted). Two recipes: ``configs/train/imagenav_cpu_bc.yaml``'s
(``frames``: 8 random frames of each of 32 episodes, mid-level fusion, distance/bearing head on frames and 4
pairs per episode) and the
paper-shaped one (``episodes``: 8 whole episodes, late fusion, GRU). Cases alternate over ``--rounds`` rounds;
figures are medians.

    MUJOCO_GL=egl OMP_WAIT_POLICY=PASSIVE .venv/bin/python bench/bench_imitation.py   # ~3 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.algos.imitation import EpisodeCache, imitation_batches, label_shards, open_label_datasets
from pipeline.algos.tasks import IMAGENAV_VIEWS
from pipeline.algos.trainer import Learner
from pipeline.config import load_config
from pipeline.training.loop import TrainConfig, build_agent

ENV = {"resolution": 64, "difficulty": "easy", "max_steps": 100, "layout": {"min_rooms": 2, "max_rooms": 3}}
RECIPES = {
    "frames": [
        "model.memory=none", "model.goal_fusion=mid", "model.aux_head=true", "imitation.batch_episodes=32",
        "imitation.frames_per_episode=8", "imitation.aux_weight=0.5", "imitation.pairs_per_episode=4",
    ],
    "episodes": ["model.goal_fusion=late", "imitation.batch_episodes=8"],
}  # fmt: skip


def make_dataset(root: Path, episodes: int) -> Path:
    out = root / "oracle"
    collect(
        CollectConfig(env="imagenav", policy="oracle", episodes=episodes, actors=2, out=str(out), formats=("mcap",),
                      split="train", seed=0, episodes_per_shard=50, env_config=ENV),
        show_progress=False,
    )  # fmt: skip
    return out


def time_steps(learner: Learner, batches, steps: int, cfg: TrainConfig) -> tuple[float, float, int]:
    """(batch seconds per step, learn seconds per step, labelled frames) over ``steps`` steps."""
    batch_s = learn_s = 0.0
    frames = 0
    for _ in range(steps):
        t0 = time.perf_counter()
        batch = next(batches)
        t1 = time.perf_counter()
        stats = learner.imitation_step(batch.episodes, batch.pairs, 1.0, cfg.imitation.aux_weight)
        t2 = time.perf_counter()
        batch_s, learn_s, frames = batch_s + t1 - t0, learn_s + t2 - t1, frames + stats["frames"]
    return batch_s / steps, learn_s / steps, frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", help="a stored ImageNav oracle dataset (default: collect one)")
    parser.add_argument("--episodes", type=int, default=300, help="episodes to collect without --dataset")
    parser.add_argument("--steps", type=int, default=6, help="gradient steps per case and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        dataset = Path(args.dataset) if args.dataset else make_dataset(Path(tmp), args.episodes)
        labels = open_label_datasets((str(dataset),), "navpipe/ImageNav-v1")
        counts = labels[0].counts()
        t0 = time.perf_counter()
        cache = EpisodeCache()
        cache.refresh(label_shards(labels))
        load_s = time.perf_counter() - t0
        cases = {}
        for recipe, overrides in RECIPES.items():
            cfg = load_config(TrainConfig, overrides=["algo=bc", "model.hidden_size=256", *overrides])
            for source in ("shards", "memory"):
                learner = Learner(build_agent(cfg, 64), cfg, {}, "imagenav")
                stream = imitation_batches(
                    labels, cfg.imitation.__class__(**{**cfg.imitation.__dict__, "steps_per_iteration": 10**9}),
                    0, 0, IMAGENAV_VIEWS, cache if source == "memory" else None,
                )  # fmt: skip
                time_steps(learner, stream, 1, cfg)  # warm-up
                cases[(recipe, source)] = (learner, stream, cfg, [])
        for r in range(args.rounds):
            order = list(cases) if r % 2 == 0 else list(reversed(cases))
            for key in order:
                learner, stream, cfg, results = cases[key]
                results.append(time_steps(learner, stream, args.steps, cfg))
    print(
        f"\n{counts['episodes']} episodes, {counts['frames']} frames; cache load {load_s:.1f} s "
        f"({counts['frames'] / load_s:.0f} frames/s); {args.threads} threads; {platform.processor() or 'cpu'}\n"
    )
    print("| recipe | source | batch s/step | learn s/step | labelled frames/step | labelled frames/s |")
    print("|---|---|---:|---:|---:|---:|")
    rates = {}
    for (recipe, source), (_, _, _, results) in cases.items():
        batch_s = statistics.median(b for b, _, _ in results)
        learn_s = statistics.median(le for _, le, _ in results)
        frames = statistics.median(f / args.steps for _, _, f in results)
        rates[(recipe, source)] = frames / (batch_s + learn_s)
        print(f"| {recipe} | {source} | {batch_s:.3f} | {learn_s:.3f} | {frames:.0f} | {rates[(recipe, source)]:.0f} |")
    for recipe in RECIPES:
        ratio = rates[(recipe, "shards")] / rates[(recipe, "memory")]
        print(f"\n{recipe}: shards / memory = {ratio:.2f}")


if __name__ == "__main__":
    main()
