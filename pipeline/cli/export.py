"""Merge a dataset's shards into one LeRobot v3 dataset (lerobot's own aggregation) with a dataset card.

Example: navpipe export datasets/imagenav --to lerobot exports/imagenav --repo-id OWNER/imagenav
Then, anywhere lerobot is installed: LeRobotDataset("OWNER/imagenav", root="exports/imagenav"), or push the
folder to the Hub (README, "Sharing an export") and load it with LeRobotDataset("OWNER/imagenav").
"""

from __future__ import annotations

import argparse

NAME = "export"
HELP = "merge a dataset's shards into one shareable LeRobot v3 dataset with a README card"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", help="dataset folder (a bare name means datasets/<name>)")
    parser.add_argument("--to", required=True, choices=["lerobot"], help="target format")
    parser.add_argument("out", help="new folder to write the exported dataset to")
    parser.add_argument(
        "--repo-id",
        help="your Hugging Face repo id, OWNER/NAME, that the export will be pushed to; recorded in the card "
        "(default local/<dataset name>, for this machine only)",
    )
    parser.add_argument(
        "--video",
        action="store_true",
        help="store camera streams as lerobot's video features (its default codec, AV1: lossy, smaller, "
        "cameras of at least 32x32 pixels) instead of lossless PNG images",
    )
    parser.add_argument("overrides", nargs="*", help=argparse.SUPPRESS)  # refused in run: no config


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import refuse_overrides
    from pipeline.store import dataset_root, export_lerobot
    from pipeline.store.export import exported_counts

    refuse_overrides(NAME, args.overrides)
    root = dataset_root(args.dataset)
    out = export_lerobot(root, args.out, repo_id=args.repo_id, video=args.video)
    counts = exported_counts(out)
    cameras = "video" if args.video else "PNG"
    print(
        f"exported {counts['episodes']} episodes, {counts['frames']} frames of {root} to {out} "
        f"(LeRobot v3, cameras as {cameras})"
    )
    return 0
