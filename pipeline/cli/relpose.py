"""Train the relative-pose network on pairs of stored ImageNav frames; report held-out ``relpose/*`` figures.

Any two stored frames of one scene are a labelled pair (their stored poses say where B lies from A), so any
ImageNav dataset trains it, whatever policy played it. Examples:
  navpipe relpose --config configs/relpose/correlation.yaml --run runs/relpose_correlation
  navpipe relpose --config configs/relpose/correlation.yaml --run runs/relpose_late fusion=late minutes=20
  navpipe relpose --resume runs/relpose_correlation      # after a kill: goes on exactly from the last checkpoint
  navpipe relpose --package runs/relpose_correlation --out models/imagenav_new controller.stop_distance=0.6

A relpose checkpoint plays as the controller over its estimate (``navpipe eval --checkpoint``); ``--package``
copies one with the controller settings given (``controller.*``, tuned on training scenes).
"""

from __future__ import annotations

import argparse

NAME = "relpose"
HELP = "train the relative-pose network (where panorama B was taken, from A) on pairs of stored frames"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file under configs/relpose/ (defaults: correlation fusion, 30 min)")
    parser.add_argument("--run", help="run folder to create (default runs/relpose_<config name>)")
    parser.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its last checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or per-evaluation summary lines")
    parser.add_argument("--package", metavar="CHECKPOINT", help="copy this checkpoint (or run's latest) to --out")
    parser.add_argument("--out", help="with --package: the folder to write (e.g. models/imagenav_relpose)")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. fusion=late minutes=10")


def config_sections() -> list[tuple[str, str, type]]:
    """The relative-pose run config, then the env config its checkpoints play (env_config.*), for --help."""
    from pipeline.cli import env_sections
    from pipeline.training.relpose import RelPoseConfig

    return [("Relative-pose config fields (RelPoseConfig)", "", RelPoseConfig), *env_sections(("imagenav",))]


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.config import load_config
    from pipeline.errors import NavpipeError
    from pipeline.training.relpose import RelPoseConfig, load_run_config, package_controller, train_relpose

    if args.package:
        if not args.out or args.config or args.run:
            raise NavpipeError("--package CHECKPOINT needs --out DIR and takes no --config or --run")
        bad = [o for o in args.overrides if not o.startswith("controller.")]
        if bad:
            raise NavpipeError(f"--package takes only controller.* overrides, not {bad}")
        controller = load_config(RelPoseConfig, None, args.overrides).controller
        out = package_controller(args.package, args.out, controller)
        print(f"packaged {args.package} as {out} (controller {controller})")
        return 0
    from pipeline.cli import run_stage

    default = f"runs/relpose_{Path(args.config).stem if args.config else 'default'}"
    return run_stage(args, RelPoseConfig, train_relpose, load_run_config, default)
