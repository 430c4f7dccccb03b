"""Train the ImageNav or IceMaze agent with PPO (+ SSL) through the rollout store; resumable.

Examples (configs/train/ holds the runs of Table 1, the CPU-scale ones prefixed ``cpu_``):
  navpipe train --config configs/train/cpu_row4_baseline.yaml --run runs/dense
  navpipe train --config configs/train/cpu_row8_sparse_ssl.yaml --run runs/sparse_ssl iterations=40 ssl.weight=0.5
  navpipe train --config configs/train/icemaze_cpu_learns.yaml --run runs/icemaze
  navpipe train --resume runs/dense          # after a kill: goes on from the last checkpoint
"""

from __future__ import annotations

import argparse

NAME = "train"
HELP = "train PPO (+SSL) from stored shards: actors play checkpoint k, the learner writes k+1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file under configs/train/ (defaults: a small CPU run)")
    parser.add_argument("--run", help="run folder to create (default runs/<config name>)")
    parser.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its last checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. iterations=20 ppo.learning_rate=3e-4")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.config import load_config
    from pipeline.errors import NavpipeError
    from pipeline.learn.loop import Run, TrainConfig

    if args.resume:
        if args.config or args.overrides:
            raise NavpipeError("--resume continues a run with its saved config; drop --config and overrides")
        run_ = Run.resume(args.resume)
    else:
        cfg = load_config(TrainConfig, args.config, args.overrides)
        name = Path(args.config).stem if args.config else "train"
        run_ = Run.create(args.run or f"runs/{name}", cfg)
    checkpoint = run_.train(show_progress=not args.quiet)
    print(f"run {run_.root}: latest checkpoint {checkpoint}; logs in {run_.root / 'logs.jsonl'}")
    return 0
