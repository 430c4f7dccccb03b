"""The one entry point, ``navpipe``: each subcommand lives in its own module of this package.

A command module exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``: it parses
arguments and calls one stage. Stages are wired in two places: here, where each subcommand runs one stage on what
another stored (``collect`` -> ``train``/``eval`` -> ``probe`` -> ``report``), and in the training loop
(``pipeline/learn/loop.py``), which runs a collection of actors per iteration and then the learner on its shards
(docs/ARCHITECTURE.md, section 2).
"""

from __future__ import annotations

import argparse
import errno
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


# What to do about an OSError no stage turned into a NavpipeError (a path the user typed, a full disk).
OS_ERROR_FIXES = {
    errno.ENOSPC: "free space on that disk (or write to another one) and rerun",
    errno.EDQUOT: "free space on that disk (or write to another one) and rerun",
    errno.ENAMETOOLONG: "use a shorter path (at most 255 characters per folder or file name)",
    errno.EACCES: "pick a folder you may write, or ask for its permissions",
    errno.EPERM: "pick a folder you may write, or ask for its permissions",
    errno.EROFS: "pick a folder on a writable disk",
    errno.ENOTDIR: "a part of the path is a file, not a folder: pick another path",
    errno.EEXIST: "pick a path that does not exist yet",
}


def os_error_line(exc: OSError) -> str:
    """One line for an OSError: what failed, on which path, and the fix."""
    where = f" ({exc.filename})" if exc.filename else ""
    fix = OS_ERROR_FIXES.get(exc.errno, "check the paths given and rerun")
    return f"{exc.strerror or exc}{where}; {fix}"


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
    except OSError as exc:
        print(f"navpipe {args.command}: error: {os_error_line(exc)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
