"""Evaluate a checkpoint on held-out test episodes: writes an eval dataset and a Table 1 style table of SR and
SPL by difficulty (table.md and results.json).

Example: navpipe eval --checkpoint runs/dense --split test --episodes 60 --out runs/dense/eval-final
Trailing key=value overrides set fields of the eval config (below); env_config.<field>, or the bare field, changes
the env config the checkpoint was trained with, for this evaluation only (e.g. ``difficulty=medium`` plays an
EASY-trained agent on MEDIUM episodes).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any, Literal

from pipeline.config import ConfigError

NAME = "eval"
HELP = "evaluate a checkpoint: SR and SPL by difficulty on held-out episodes"

FLAGS = ("split", "episodes", "actors", "seed", "out")


@dataclass
class EvalConfig:
    """What ``navpipe eval`` plays; the checkpoint's run config gives the env and its env config."""

    split: Literal["train", "test"] = "test"  # the scenes played, for an env with a split (ImageNav)
    episodes: int = 60
    actors: int = 2  # actor processes playing the episodes
    seed: int = 0  # the same seed plays the same episodes
    out: str | None = None  # output folder; None: <checkpoint>/eval-<split>
    # The env config played: the checkpoint's run's, with the fields given here changed.
    env_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"--episodes={self.episodes} must be at least 1")
        if self.actors < 1:
            raise ConfigError(f"--actors={self.actors} must be at least 1 (actor processes playing the episodes)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint folder, or a run folder (its latest)")
    parser.add_argument("--split", choices=["train", "test"], help="default test")
    parser.add_argument("--episodes", type=int, help="default 60")
    parser.add_argument("--actors", type=int, help="default 2")
    parser.add_argument("--seed", type=int, help="default 0")
    parser.add_argument("--out", help="output folder (default <checkpoint>/eval-<split>)")
    parser.add_argument("overrides", nargs="*", help="key=value config fields, e.g. difficulty=medium (see below)")


def config_sections() -> list[tuple[str, str, type]]:
    """The eval config, then each env's config (env_config.*), for --help."""
    from pipeline.actors.envs import ENVS
    from pipeline.cli import env_sections

    return [("Eval config fields (EvalConfig)", "", EvalConfig), *env_sections(tuple(ENVS))]


def load_eval_config(args: argparse.Namespace, env: str, run_env_config: dict[str, Any]) -> EvalConfig:
    """The flags, then the trailing key=value pairs (fields of ``env``'s config bare or under env_config.), with
    the env fields given set within the run's env config, nested ones included."""
    from pipeline.cli import env_config_class
    from pipeline.config import load_config, merge, route_overrides

    flags = [f"{name}={getattr(args, name)}" for name in FLAGS if getattr(args, name) is not None]
    cfg = load_config(EvalConfig, overrides=flags + route_overrides(args.overrides, EvalConfig, env_config_class(env)))
    cfg.env_config = merge(run_env_config, cfg.env_config)
    return cfg


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.actors.envs import env_entry
    from pipeline.checkpoints.files import load_checkpoint, resolve_checkpoint
    from pipeline.errors import NavpipeError
    from pipeline.training.evaluate import evaluate_checkpoint

    checkpoint = resolve_checkpoint(args.checkpoint)
    run_config = load_checkpoint(checkpoint).meta.get("config", {})
    entry = env_entry(run_config.get("env", "imagenav"))
    cfg = load_eval_config(args, entry.name, dict(run_config.get("env_config", {})))
    out = Path(cfg.out) if cfg.out else checkpoint / f"eval-{cfg.split}"
    if (out / "dataset").exists():
        raise NavpipeError(f"{out} already holds an evaluation; pass another --out")
    result = evaluate_checkpoint(
        checkpoint,
        out,
        episodes=cfg.episodes,
        env=entry.name,
        actors=cfg.actors,
        env_config=cfg.env_config,
        seed=cfg.seed,
        split=cfg.split if entry.has_split else None,
        show_progress=True,
    )
    print((out / "table.md").read_text())
    print(f"{result['episodes']} episodes; results in {out}/results.json and {out}/table.md")
    return 0
