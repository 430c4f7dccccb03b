"""Evaluate a checkpoint on held-out test episodes: writes an eval dataset and a Table 1 style table of SR and
SPL by difficulty (table.md and results.json).

Example: navpipe eval --checkpoint runs/dense --split test --episodes 60 --out runs/dense/eval-final
Trailing key=value pairs change the env config the checkpoint was trained with, for this evaluation only (e.g.
``difficulty=medium`` plays an EASY-trained agent on MEDIUM episodes).
"""

from __future__ import annotations

import argparse

NAME = "eval"
HELP = "evaluate a checkpoint: SR and SPL by difficulty on held-out episodes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder, or a run folder (its latest)")
    parser.add_argument("--split", choices=["train", "test"], default="test")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="output folder (default <checkpoint>/eval-<split>)")
    parser.add_argument("overrides", nargs="*", help="key=value env config fields, e.g. difficulty=medium")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.config import apply_overrides
    from pipeline.errors import NavpipeError
    from pipeline.learn.checkpoint import load_checkpoint, resolve_checkpoint
    from pipeline.learn.evaluate import evaluate_checkpoint

    if args.episodes < 1:
        raise NavpipeError(f"--episodes={args.episodes} must be at least 1")
    if args.actors < 1:
        raise NavpipeError(f"--actors={args.actors} must be at least 1 (actor processes playing the episodes)")
    checkpoint = resolve_checkpoint(args.checkpoint)
    run_config = load_checkpoint(checkpoint).meta.get("config", {})
    env_config = apply_overrides(dict(run_config.get("env_config", {})), args.overrides)
    out = Path(args.out) if args.out else checkpoint / f"eval-{args.split}"
    if (out / "dataset").exists():
        raise NavpipeError(f"{out} already holds an evaluation; pass another --out")
    result = evaluate_checkpoint(
        checkpoint,
        out,
        episodes=args.episodes,
        env=run_config.get("env", "imagenav"),
        actors=args.actors,
        env_config=env_config,
        seed=args.seed,
        split=args.split if run_config.get("env", "imagenav") == "imagenav" else None,
        show_progress=True,
    )
    print((out / "table.md").read_text())
    print(f"{result['episodes']} episodes; results in {out}/results.json and {out}/table.md")
    return 0
