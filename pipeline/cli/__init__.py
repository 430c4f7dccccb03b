"""The one entry point, ``navpipe``: each subcommand lives in its own module of this package.

A command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``: it parses
arguments and calls one stage. Stages are wired in two places: here, where each subcommand runs one stage on what
another stored (``collect`` -> ``train``/``eval`` -> ``probe`` -> ``report``), and in the training loop
(``pipeline/learn/loop.py``), which runs a collection of actors per iteration and then the learner on its shards
(docs/ARCHITECTURE.md, section 2).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# One line per subcommand, in the order `navpipe --help` lists them.
COMMANDS = (
    "demo",
    "render",
    "episodes",
    "collect",
    "validate",
    "export",
    "train",
    "relpose",
    "eval",
    "probe",
    "report",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="navpipe",
        description="Data-centric pipeline for visual navigation: collect -> train -> probe -> report.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"pipeline.cli.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.__doc__)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    # MUJOCO_GL is set by pipeline/__init__.py, which ran before this module. Idle OpenMP threads must sleep,
    # not spin: on 2 shared cores spinning made a learner update 17x slower (docs/BENCHMARKS.md, Learner). Read
    # once when torch loads, so it is set before any stage imports torch.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from pipeline.errors import NavpipeError

    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except NavpipeError as exc:
        print(f"navpipe {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
