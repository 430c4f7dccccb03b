"""Evaluate a checkpoint or a named policy on held-out episodes: writes an eval dataset, a Table 1 style table of
SR and SPL by difficulty with 95% intervals (table.md), and one row per episode (results.json).

By default it plays the standard protocol: ImageNav's shipped test set test-v1 (420 episodes) under the task's own
rules (500 steps, success within 1 m, 3-8 room apartments), whatever the checkpoint trained on.
protocol=validation plays the same rules on val-v1, 420 episodes in 14 scenes outside test-v1 and training: make
every choice between runs and checkpoints there, and report on test-v1. protocol=training plays the checkpoint's
own training config instead (episodes drawn from the held-out scenes). --episodes N below a set's size plays a
stratified subset of it (its difficulty mix, spread over its scenes, drawn by --seed), and the table says so; it
also says when a checkpoint's weights were unverified (NAVPIPE_ACCEPT_UNVERIFIED_WEIGHTS=1).

Examples:
  navpipe eval --checkpoint models/imagenav_relpose
  navpipe eval --checkpoint runs/agent/checkpoints/ckpt_000004 protocol=validation
  navpipe eval --policy oracle --env imagenav
  navpipe eval --checkpoint runs/dense protocol=training --episodes 60 difficulty=medium
Trailing key=value overrides set fields of the eval config (below); env_config.<field>, or the bare field, changes
the env config played, for this evaluation only. Under the standard protocol the task's fields (max_steps, layout,
difficulty, episode_set, ...) are fixed; change them with protocol=training.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any, Literal

from pipeline.config import ConfigError
from pipeline.training.evaluate import PROTOCOLS, check_eval_target, protocol_split  # no torch: bad flags are quick

NAME = "eval"
HELP = "evaluate a checkpoint: SR and SPL by difficulty on held-out episodes (the standard protocol by default)"

FLAGS = ("split", "episodes", "actors", "seed", "out", "protocol")


@dataclass
class EvalConfig:
    """What ``navpipe eval`` plays; the checkpoint's run config gives the env and the config its policy sees."""

    # "standard": the env's benchmark (ImageNav: test-v1 under the task's rules); "validation": the same rules on
    # its validation set (val-v1), for choosing between runs; "training": the checkpoint's own env config.
    protocol: Literal["standard", "validation", "training"] = "standard"
    # The scenes played, for an env with a split (ImageNav); None: the protocol's (test, or val for validation).
    split: Literal["train", "val", "test"] | None = None
    # None: every episode of a fixed episode set (test-v1: 420), else 60; fewer than the set holds: a stratified
    # subset of it (the set's difficulty mix, spread over its scenes), drawn by the seed.
    episodes: int | None = None
    actors: int = 2  # actor processes playing the episodes
    seed: int = 0  # the same seed plays the same episodes
    out: str | None = None  # output folder; None: runs/eval/<policy>-<protocol>-seed<seed>
    # The env config played: the protocol's, with the fields given here changed.
    env_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ConfigError(f"protocol={self.protocol!r} is not one of {list(PROTOCOLS)}")
        if self.episodes is not None and self.episodes < 1:
            raise ConfigError(f"--episodes={self.episodes} must be at least 1")
        if self.actors < 1:
            raise ConfigError(f"--actors={self.actors} must be at least 1 (actor processes playing the episodes)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--checkpoint", help="checkpoint folder, or a run folder (its latest)")
    who.add_argument("--policy", help="a named policy instead of a checkpoint: random, oracle, pose-controller")
    parser.add_argument("--env", help="the env a named --policy plays (default imagenav); a checkpoint names its own")
    parser.add_argument("--protocol", choices=list(PROTOCOLS), help="default standard")
    parser.add_argument("--split", choices=["train", "val", "test"], help="default: the protocol's (test; val)")
    parser.add_argument(
        "--episodes",
        type=int,
        help="default: the whole test set (test-v1: 420), else 60; fewer: a stratified subset of it",
    )
    parser.add_argument("--actors", type=int, help="default 2")
    parser.add_argument("--seed", type=int, help="default 0")
    parser.add_argument("--out", help="output folder (default runs/eval/<policy>-<protocol>-seed<seed>)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("overrides", nargs="*", help="key=value config fields, e.g. geom_detail=low (see below)")


def config_sections() -> list[tuple[str, str, type]]:
    """The eval config, then each env's config (env_config.*), for --help."""
    from pipeline.actors.envs import ENVS
    from pipeline.cli import env_sections

    return [("Eval config fields (EvalConfig)", "", EvalConfig), *env_sections(tuple(ENVS))]


def load_eval_config(args: argparse.Namespace, env: str) -> EvalConfig:
    """The flags, then the trailing key=value pairs (fields of ``env``'s config bare or under env_config.)."""
    from pipeline.cli import env_config_class
    from pipeline.config import load_config, route_overrides

    flags = [f"{name}={getattr(args, name)}" for name in FLAGS if getattr(args, name) is not None]
    return load_config(EvalConfig, overrides=flags + route_overrides(args.overrides, EvalConfig, env_config_class(env)))


def played_env_config(entry: Any, cfg: EvalConfig, run_env_config: dict[str, Any]) -> dict[str, Any]:
    """The protocol's env config with the user's env fields set; under the standard protocol a task field is
    refused, since the figures would no longer be the benchmark's."""
    from pipeline.config import merge
    from pipeline.training.evaluate import protocol_env_config

    benchmark = entry.load_benchmark()
    if cfg.protocol in ("standard", "validation") and benchmark is not None:
        if cfg.split not in (None, protocol_split(cfg.protocol)):
            raise ConfigError(
                f"--split {cfg.split}: the {cfg.protocol} protocol plays the {protocol_split(cfg.protocol)} scenes; "
                "pass protocol=training to play other ones"
            )
        fixed = sorted(set(cfg.env_config) & set(benchmark.TASK_FIELDS))
        if fixed:
            raise ConfigError(
                f"{fixed[0]} is fixed by the standard protocol ({benchmark.DESCRIPTION}); pass protocol=training "
                "to play the checkpoint's own task with it changed"
            )
    return merge(protocol_env_config(entry, cfg.protocol, run_env_config), cfg.env_config)


def default_out(policy: str, cfg: EvalConfig) -> str:
    """``runs/eval/<name>-<protocol>-seed<seed>``: outside ``models/``, so evaluating a shipped model leaves its
    folder as shipped. A checkpoint of a run is named ``<run>-<checkpoint>``."""
    from pathlib import Path

    path = Path(policy)
    name = f"{path.parent.parent.name}-{path.name}" if path.parent.name == "checkpoints" else path.name
    return f"runs/eval/{name}-{cfg.protocol}-seed{cfg.seed}"


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.actors.envs import env_entry, is_named_policy
    from pipeline.errors import NavpipeError

    if args.checkpoint is not None:
        if args.env is not None:
            raise NavpipeError("--env is for a named --policy; a checkpoint plays the env its run trained on")
        from pipeline.checkpoints.folders import read_meta, resolve_checkpoint

        policy = resolve_checkpoint(args.checkpoint)
        run_config = read_meta(policy).get("config", {})  # without torch: bad input is refused in a moment
        entry = env_entry(run_config.get("env", "imagenav"))
        run_env_config = dict(run_config.get("env_config", {}))
    else:
        if not is_named_policy(args.policy):
            raise NavpipeError(f"--policy {args.policy!r} is not a named policy; pass a checkpoint with --checkpoint")
        policy, entry, run_env_config = args.policy, env_entry(args.env or "imagenav"), {}
    cfg = load_eval_config(args, entry.name)
    env_config = played_env_config(entry, cfg, run_env_config)
    out = Path(cfg.out or default_out(str(policy), cfg))
    check_eval_target(out)  # before the weights are read: an --out of another stage is refused in a moment
    if args.checkpoint is not None:
        from pipeline.checkpoints.files import load_checkpoint

        load_checkpoint(policy)  # the weights against their recorded checksum, before anything is written
    from pipeline.training.evaluate import evaluate_policy

    result = evaluate_policy(
        policy,
        out,
        entry=entry,
        env_config=env_config,
        episodes=cfg.episodes,
        protocol=cfg.protocol,
        actors=cfg.actors,
        seed=cfg.seed,
        split=(cfg.split or protocol_split(cfg.protocol)) if entry.has_split else None,
        name=Path(str(policy)).name if args.checkpoint else str(policy),
        show_progress=not args.quiet,
    )
    print((out / "table.md").read_text())
    outcomes = ", ".join(f"{k} {v}" for k, v in result["outcomes"].items())
    print(
        f"{result['episodes']} episodes in {result['wall_s']:.0f} s ({outcomes}); per-episode rows in "
        f"{out}/results.json"
    )
    return 0
