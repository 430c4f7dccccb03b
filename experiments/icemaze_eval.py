"""Held-out evaluation of IceMaze runs: each run's latest checkpoint on the seed's task, SR by icy hallway.

Plays ``--episodes`` episodes with collect seed ``--seed`` (training runs use seed 0, so seed 7 shares no
episode seed with them), the layout drawn by the env's 50% swap, and prints one markdown row per run: SR with
the number of episodes of each layout, and how the episodes ended.

    MUJOCO_GL=egl .venv/bin/python experiments/icemaze_eval.py runs/icemaze_learns runs/icemaze_bc --seed 7
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from pipeline.checkpoints.files import load_checkpoint
from pipeline.checkpoints.folders import resolve_checkpoint
from pipeline.store import RolloutDataset
from pipeline.training.evaluate import evaluate_checkpoint


def evaluate(run: Path, episodes: int, seed: int, actors: int) -> str:
    """One markdown row for ``run``'s latest checkpoint (evaluated again only if its folder is missing)."""
    checkpoint = resolve_checkpoint(run)
    out = run / f"eval-final-s{seed}-n{episodes}"
    if not (out / "results.json").is_file():
        env_config = load_checkpoint(checkpoint).meta["config"].get("env_config", {})
        evaluate_checkpoint(
            checkpoint, out, episodes=episodes, env="icemaze", actors=actors, env_config=env_config, seed=seed,
            split=None,
        )  # fmt: skip
    summary = json.loads((out / "results.json").read_text())["summary"]
    metas = [ep.meta for ep in RolloutDataset.open(out / "dataset").episodes(fields=["action"])]
    layouts = Counter(m["icy_hallway"] for m in metas)
    ends = Counter(m["termination"] for m in metas)
    frames = load_checkpoint(checkpoint).meta.get("frames", 0)

    def cell(layout: str) -> str:
        return f"{summary.get(f'sr/icy_{layout}', 0.0):.2f} ({layouts[layout]})"

    ended = ", ".join(f"{k} {v}" for k, v in ends.most_common())
    return (
        f"| {run.name} | {checkpoint.name} | {frames:,} | {cell('left')} | {cell('right')} | "
        f"{summary['sr/overall']:.2f} | {ended} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--episodes", type=int, default=80)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--actors", type=int, default=2)
    args = parser.parse_args()
    print("| run | checkpoint | env steps trained | SR icy left (n) | SR icy right (n) | SR | how episodes ended |")
    print("|---|---|---:|---:|---:|---:|---|")
    for run in args.runs:
        print(evaluate(run, args.episodes, args.seed, args.actors), flush=True)


if __name__ == "__main__":
    main()
