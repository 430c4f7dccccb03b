"""Check a dataset: manifest against files, checksums, schemas, counts, episode continuity; print a summary.

Example: navpipe validate datasets/imagenav

Exit status 0 when the dataset is intact, 1 with one ``problem:`` line per problem otherwise.
"""

from __future__ import annotations

import argparse
import sys

NAME = "validate"
HELP = "check a dataset's shards against its manifest and summarise it (episodes, frames, SR/SPL)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", help="dataset folder (a bare name means datasets/<name>)")
    parser.add_argument("overrides", nargs="*", help=argparse.SUPPRESS)  # refused in run: no config


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import refuse_overrides
    from pipeline.store import dataset_root, validate_dataset

    refuse_overrides(NAME, args.overrides)
    report = validate_dataset(dataset_root(args.dataset))
    print(report.render(), file=sys.stdout if report.ok else sys.stderr)
    return 0 if report.ok else 1
