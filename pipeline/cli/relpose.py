"""Train the relative-pose network on pairs of stored ImageNav frames; report held-out ``relpose/*`` figures.

Any two stored frames of one scene are a labelled pair (their stored poses say where B lies from A), so any
ImageNav dataset trains it, whatever policy played it. Examples:
  navpipe relpose --config configs/relpose/correlation.yaml --run runs/relpose_correlation
  navpipe relpose --config configs/relpose/correlation.yaml --run runs/relpose_late fusion=late minutes=20
"""

from __future__ import annotations

import argparse

NAME = "relpose"
HELP = "train the relative-pose network (where panorama B was taken, from A) on pairs of stored frames"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file under configs/relpose/ (defaults: correlation fusion, 30 min)")
    parser.add_argument("--run", help="run folder to create (default runs/relpose_<config name>)")
    parser.add_argument("--quiet", action="store_true", help="no per-evaluation summary lines")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. fusion=late minutes=10")


def config_sections() -> list[tuple[str, str, type]]:
    """The relative-pose run config, for --help."""
    from pipeline.relpose.train import RelPoseConfig

    return [("Relative-pose config fields (RelPoseConfig)", "", RelPoseConfig)]


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.config import load_config, route_overrides
    from pipeline.relpose.train import RelPoseConfig, train_relpose

    cfg = load_config(RelPoseConfig, args.config, route_overrides(args.overrides, RelPoseConfig, None))
    root = Path(args.run or f"runs/relpose_{Path(args.config).stem if args.config else 'default'}")
    last = train_relpose(cfg, root, show_progress=not args.quiet)
    print(f"run {root}: last checkpoint {last}; logs in {root / 'logs.jsonl'}")
    return 0
