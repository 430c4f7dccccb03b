"""Back-to-back A/B of the learner's update between two checkouts of navpipe, in alternating fresh processes.

The machine's speed drifts by 20-35% within a day (docs/BENCHMARKS.md), so a change to the learner is judged
against the previous commit measured in the same minutes, not against an older table. Each run of this script
is one process that imports the ``pipeline`` of ``--tree`` (the editable install would otherwise import the
main checkout's) and times ``Learner.update`` of small_cnn PPO and PPO+SSL on one fixed dataset: ``--rounds``
updates of each, alternating, after a warm-up update, medians and the range printed as one line.

    git worktree add /tmp/prev HEAD~1
    for i in 1 2; do for tree in /tmp/prev .; do
        OMP_WAIT_POLICY=ACTIVE .venv/bin/python bench/ab_learner.py --tree $tree --dataset /tmp/ab-dataset
    done; done

The dataset is made on first use (``bench_learner``'s: 8 synthetic ImageNav episodes of the oracle policy, 289
frames) and reused, so both trees update on the same episodes. The lines say which tree, precision, OpenMP
wait policy (read when torch loads: set it in the environment, as above) and augmentation threads (the learner's
``augment_threads``, which ``bench_learner.make_learner`` picks to suit that wait policy) each process ran with.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1], help="a navpipe checkout")
    parser.add_argument("--dataset", type=Path, required=True, help="made here on first use, then reused")
    parser.add_argument("--precision", default="fp32", choices=("fp32", "bf16"))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    tree = args.tree.resolve()
    sys.path[:0] = [str(tree), str(tree / "bench")]  # this tree's pipeline and bench_learner, not the installed one
    import torch
    from bench_learner import env_config_of, make_dataset, make_learner

    from pipeline.store import RolloutDataset

    torch.set_num_threads(args.threads)
    shape = argparse.Namespace(resolution=64, max_steps=64, episodes=8)
    make_dataset(args.dataset, shape)
    episodes = list(RolloutDataset.open(args.dataset).episodes(format="mcap"))
    frames = sum(len(ep) for ep in episodes)
    learners = {
        loss: make_learner("small_cnn", ssl, "episodic", env_config_of(shape), 64, "cpu", args.precision)
        for loss, ssl in (("PPO", False), ("PPO+SSL", True))
    }
    for learner in learners.values():
        learner.update(episodes[:2])  # warm-up, untimed
    times: dict[str, list[float]] = {loss: [] for loss in learners}
    for _ in range(args.rounds):
        for loss, learner in learners.items():
            start = time.perf_counter()
            learner.update(episodes)
            times[loss].append(time.perf_counter() - start)
    rates = " ".join(
        f"{loss} {frames / statistics.median(t):.1f} [{frames / max(t):.0f}-{frames / min(t):.0f}]"
        for loss, t in times.items()
    )
    policy = os.environ.get("OMP_WAIT_POLICY", "unset")
    # A tree older than the learner's augment_threads setting chose from the wait policy itself.
    augment = getattr(learners["PPO"].cfg, "augment_threads", "by wait policy")
    print(
        f"{tree} {args.precision} {args.threads} threads OMP_WAIT_POLICY={policy} augment_threads={augment}: "
        f"frames/s {rates}",
        flush=True,
    )


if __name__ == "__main__":
    main()
