"""The README's main job on small defaults. For now: render a few ImageNav episodes with the oracle policy and
write their top-down maps and panoramas as PNGs under outputs/demo/."""

from __future__ import annotations

import argparse

NAME = "demo"
HELP = "run the main job on small defaults (what `make demo` runs)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="outputs/demo", help="output folder (default outputs/demo)")


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import render

    render_args = argparse.Namespace(
        episodes=3,
        policy="oracle",
        split="test",
        difficulty="any",
        resolution=64,
        seed=0,
        out=args.out,
        overrides=[],
    )
    return render.run(render_args)
