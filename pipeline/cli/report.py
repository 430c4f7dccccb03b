"""Write one markdown report with PNG figures for one or more training runs: learning curves (Figure 4), Table 1,
Table 2 (probe results), sample episode maps (Figure 6) and, for IceMaze, the paths on both layouts.

Examples:
  navpipe report runs/cpu_row5_episodic runs/cpu_row7_sparse --out outputs/report
  navpipe report runs/dense --probes outputs/probe --icemaze --out outputs/report
"""

from __future__ import annotations

import argparse

NAME = "report"
HELP = "write a markdown report with figures: curves, Table 1, Table 2, episode maps, IceMaze paths"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders written by navpipe train --run")
    parser.add_argument("--out", default="outputs/report", help="report folder (default outputs/report)")
    parser.add_argument(
        "--probes", action="append", default=[], metavar="DIR", help="navpipe probe --out folder (repeatable)"
    )
    parser.add_argument("--icemaze", action="store_true", help="add IceMaze paths on both hallway layouts")
    parser.add_argument("--episodes", type=int, default=2, help="sample episodes drawn per run (default 2)")


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import looks_like_override, refuse_overrides
    from pipeline.errors import NavpipeError
    from pipeline.report import write_report

    refuse_overrides(NAME, [run for run in args.runs if looks_like_override(run)])
    if args.episodes < 0:
        raise NavpipeError(f"--episodes={args.episodes} must be 0 or more")
    report = write_report(args.runs, args.out, probes=args.probes, icemaze=args.icemaze, episodes_per_run=args.episodes)
    figures = sorted(p.name for p in report.parent.rglob("*.png"))
    print(f"wrote {report} with {len(figures)} figures")
    return 0
