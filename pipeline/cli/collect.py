"""Play an env with K actor processes and store every episode as LeRobot v3 and/or MCAP shards.

Examples:
  navpipe collect --env imagenav --policy oracle --episodes 16 --actors 2 --format lerobot,mcap --out demo
  navpipe collect --config configs/collect/smoke.yaml resolution=32 episodes_per_shard=4
  navpipe collect --env imagenav --policy oracle --episodes 64 --actors 16 --ray auto --out /shared/datasets/oracle

Trailing key=value overrides follow the one rule below: fields of the collect config (configs/collect/*.yaml),
and of the env's config as env_config.<field> or bare (``resolution=32`` is ``env_config.resolution=32``).
Collecting into an existing dataset appends shards if the env config matches, and refuses otherwise.
"""

from __future__ import annotations

import argparse

NAME = "collect"
HELP = "play an env with actor processes and store the episodes (LeRobot v3 / MCAP shards)"

FLAGS = {
    "env": "env",
    "policy": "policy",
    "episodes": "episodes",
    "actors": "actors",
    "envs_per_actor": "envs_per_actor",
    "format": "formats",
    "out": "out",
    "split": "split",
    "seed": "seed",
    "episodes_per_shard": "episodes_per_shard",
    "oracle_mix": "oracle_mix",
    "ray": "ray",
    "vector_env": "vector_env",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", help="imagenav | icemaze | synthetic (render-free stand-in; default imagenav)")
    parser.add_argument(
        "--policy",
        help="random | oracle | pose-controller (ImageNav: the relative-pose controller on the true goal pose) | "
        "path to a checkpoint (default random)",
    )
    parser.add_argument("--episodes", type=int, help="episodes to collect in total (default 8)")
    parser.add_argument("--actors", type=int, help="actor processes, each with its own shards (default 2)")
    parser.add_argument("--envs-per-actor", dest="envs_per_actor", type=int, help="vector env size (default 1)")
    parser.add_argument(
        "--vector-env",
        dest="vector_env",
        choices=("native", "sync"),
        help="native: the env's own vector env where it has one (ImageNav's, default); sync: SyncVectorEnv",
    )
    parser.add_argument("--format", help="comma list of lerobot, mcap (default lerobot,mcap)")
    parser.add_argument("--out", help="dataset folder; a bare name goes under datasets/ (default imagenav)")
    parser.add_argument("--split", help="train | test (default: the env config's)")
    parser.add_argument("--seed", type=int, help="collection seed (default 0)")
    parser.add_argument("--episodes-per-shard", dest="episodes_per_shard", type=int, help="default 16")
    parser.add_argument(
        "--oracle-mix",
        dest="oracle_mix",
        type=float,
        help="DAgger's mixture: the env's oracle acts with this probability at each step instead of --policy",
    )
    parser.add_argument(
        "--ray",
        metavar="local|auto|HOST:PORT",
        help="actors as Ray actors, one per CPU: local starts a Ray cluster for this command, auto joins the "
        "running one, HOST:PORT is its head node; the --out folder must be on storage every node sees",
    )
    parser.add_argument("--config", help="YAML file with collect settings, e.g. configs/collect/imagenav.yaml")
    parser.add_argument(
        "--quiet", "--no-progress", dest="quiet", action="store_true", help="no progress bar (--no-progress: the same)"
    )
    parser.add_argument(
        "overrides", nargs="*", help="key=value config fields, e.g. episodes_per_shard=4 resolution=32 (see below)"
    )


def _overrides(args: argparse.Namespace) -> list[str]:
    """Flags given on the command line, then the trailing key=value pairs, as overrides of CollectConfig."""
    from pipeline.actors import CollectConfig
    from pipeline.cli import chosen_env, env_config_class
    from pipeline.config import route_overrides

    flags = [f"{field}={getattr(args, flag)}" for flag, field in FLAGS.items() if getattr(args, flag) is not None]
    env_cls = env_config_class(chosen_env(CollectConfig, args.config, flags + args.overrides))
    return flags + route_overrides(args.overrides, CollectConfig, env_cls)


def config_sections() -> list[tuple[str, str, type]]:
    """The collect config, then each env's config (env_config.*), for --help."""
    from pipeline.actors import CollectConfig
    from pipeline.actors.envs import ENVS
    from pipeline.cli import env_sections

    return [("Collect config fields (CollectConfig)", "", CollectConfig), *env_sections(tuple(ENVS))]


def run(args: argparse.Namespace) -> int:
    from pipeline.actors import CollectConfig, collect
    from pipeline.config import load_config

    cfg = load_config(CollectConfig, args.config, _overrides(args))
    result = collect(cfg, show_progress=not args.quiet)
    print(
        f"collected {result.episodes} episodes, {result.frames} frames in {result.seconds:.1f} s "
        f"({result.episodes / result.seconds:.2f} episodes/s, {result.frames_per_s:.0f} frames/s) "
        f"into {result.root} as {', '.join(cfg.formats) or 'nothing (store off)'}"
    )
    return 0
