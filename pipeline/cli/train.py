"""Train the ImageNav or IceMaze agent with PPO (+ SSL) through the rollout store; resumable.

Examples (configs/train/ holds the runs of Table 1, the CPU-scale ones prefixed ``cpu_``):
  navpipe train --config configs/train/cpu_row4_baseline.yaml --run runs/dense
  navpipe train --config configs/train/cpu_row8_sparse_ssl.yaml --run runs/sparse_ssl iterations=40 ssl.weight=0.5
  navpipe train --config configs/train/icemaze_cpu_learns.yaml --run runs/icemaze
  navpipe train --resume runs/dense          # after a kill: goes on from the last checkpoint
  navpipe train --config configs/train/cpu_row4_baseline.yaml --run /shared/runs/dense --ray auto
  torchrun --nproc-per-node 2 -m pipeline.cli train --config configs/train/cpu_row4_baseline.yaml --run-dir runs/ddp

Trailing key=value overrides set fields of the train config (below), env fields as env_config.<field> or bare
(``resolution=32``), the same rule as every command's.

Under torchrun every rank learns from its own part of each iteration's episodes and gradients are summed over
ranks (DDP); rank 0 collects, evaluates and writes checkpoints and logs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "train"
HELP = "train PPO (+SSL) from stored shards: actors play checkpoint k, the learner writes k+1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file under configs/train/ (defaults: a small CPU run)")
    parser.add_argument(
        "--run",
        "--run-dir",  # the spelling to use under torchrun, whose own parser takes --run for its --run-path
        dest="run",
        help="run folder to create (default runs/<config name>)",
    )
    parser.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its last checkpoint")
    parser.add_argument(
        "--ray",
        metavar="local|auto|HOST:PORT",
        help="the training actors as Ray actors, as for collect (the config's ray=; with --resume, for this run)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. iterations=20 ppo.learning_rate=3e-4")


def config_sections() -> list[tuple[str, str, type]]:
    """The train config (its nested ppo.*, ssl.*, ... by dotted name), then each trainable env's config."""
    from typing import get_args, get_type_hints

    from pipeline.cli import env_sections
    from pipeline.training.config import TrainConfig

    envs = get_args(get_type_hints(TrainConfig)["env"])
    return [("Train config fields (TrainConfig)", "", TrainConfig), *env_sections(envs)]


def _overrides(args: argparse.Namespace) -> list[str]:
    """--ray, then the trailing key=value pairs, as overrides of TrainConfig."""
    from pipeline.cli import chosen_env, env_config_class
    from pipeline.config import route_overrides
    from pipeline.training.config import TrainConfig

    env_cls = env_config_class(chosen_env(TrainConfig, args.config, args.overrides))
    return [*([f"ray={args.ray}"] if args.ray else []), *route_overrides(args.overrides, TrainConfig, env_cls)]


def complete_line(root: Path) -> str | None:
    """What ``--resume`` says of a run with nothing left to do, else None: every iteration is checkpointed and
    logged (a kill between the last checkpoint and its log line leaves that line, and its evaluation, to do).
    Said before the run is opened, so a finished run's folder gets no new file (a TensorBoard events file)."""
    from pipeline.checkpoints.folders import latest_checkpoint
    from pipeline.checkpoints.run_folder import unlogged_record
    from pipeline.training.loop import Run

    iterations = Run.resume(root).cfg.iterations
    checkpoint = latest_checkpoint(root)
    if checkpoint is None or int(checkpoint.name.split("_")[-1]) < iterations or unlogged_record(root) is not None:
        return None
    return f"run {root} is complete (checkpoint {checkpoint.name} of {iterations} iterations); nothing to do"


def run(args: argparse.Namespace) -> int:
    import contextlib
    import dataclasses
    import os

    from pipeline.config import load_config
    from pipeline.errors import NavpipeError
    from pipeline.training.config import TrainConfig

    # The config is checked first, from torch-free modules: bad input is refused before a network loads.
    if args.resume:
        if args.config or args.overrides:
            raise NavpipeError("--resume continues a run with its saved config; drop --config and overrides")
        root, cfg = Path(args.resume), None
        if (line := complete_line(root)) is not None:
            if int(os.environ.get("RANK", "0")) == 0:  # under torchrun, one line for all ranks
                print(line)
            return 0
    else:
        cfg = load_config(TrainConfig, args.config, _overrides(args))
        root = Path(args.run or f"runs/{Path(args.config).stem if args.config else 'train'}")
    from pipeline.actors.ray_actors import ray_cluster
    from pipeline.training.loop import Run
    from pipeline.training.ranks import torchrun_world_size

    if torchrun_world_size() > 1:
        from pipeline.training.distributed_run import train_on_ranks

        main, checkpoint = train_on_ranks(root, cfg, args.ray, show_progress=not args.quiet)
    else:
        run_ = Run.resume(root) if cfg is None else Run.create(root, cfg)
        if args.ray:
            run_.cfg = dataclasses.replace(run_.cfg, ray=args.ray)
        actors = ray_cluster(run_.cfg.ray, run_.cfg.actors) if run_.cfg.ray else contextlib.nullcontext()
        with actors:
            main, checkpoint = True, run_.train(show_progress=not args.quiet)
    if main:
        print(f"run {root}: latest checkpoint {checkpoint}; logs in {root / 'logs.jsonl'}")
    return 0
