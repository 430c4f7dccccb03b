"""Generate a fixed ImageNav evaluation episode set (a versioned, gzipped JSON file like habitat's).

The package ships `test-v1` (pipeline/data/imagenav_test_v1.json.gz); regenerate it after changing the scene
generator with: navpipe episodes --split test --per-difficulty 10 --out pipeline/data/imagenav_test_v1.json.gz
"""

from __future__ import annotations

import argparse

NAME = "episodes"
HELP = "generate a fixed ImageNav evaluation episode set"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--split", choices=["train", "val", "test"], default="test")
    parser.add_argument("--per-difficulty", type=int, default=10, help="episodes per difficulty per scene")
    parser.add_argument("--seed", type=int, default=2022)
    parser.add_argument("--out", required=True, help="output file (.json or .json.gz)")
    parser.add_argument("overrides", nargs="*", help="ImageNav config overrides, e.g. layout.max_rooms=5")


def config_sections() -> list[tuple[str, str, type]]:
    """ImageNav's config, this command's config, for --help."""
    from pipeline.envs.imagenav.config import ImageNavConfig

    return [("ImageNav config fields (ImageNavConfig)", "", ImageNavConfig)]


def run(args: argparse.Namespace) -> int:
    from pipeline.config import load_config, route_overrides
    from pipeline.envs.imagenav.config import ImageNavConfig
    from pipeline.envs.imagenav.episode_sets import write_default_set
    from pipeline.errors import NavpipeError

    if args.per_difficulty < 1:
        raise NavpipeError(f"--per-difficulty={args.per_difficulty} must be at least 1")
    config = load_config(ImageNavConfig, overrides=route_overrides(args.overrides, ImageNavConfig, None))
    path = write_default_set(args.out, config, args.split, args.per_difficulty, args.seed)
    print(f"wrote {path}")
    return 0
