"""Play a few ImageNav episodes and write, for each, a top-down map with the path and a sheet of panoramas.

Example: navpipe render --episodes 3 --policy oracle --split test --out outputs/render
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "render"
HELP = "render ImageNav episodes for a look: top-down maps and panoramas as PNGs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--episodes", type=int, default=3, help="number of episodes (default 3)")
    parser.add_argument("--policy", choices=["oracle", "random"], default="oracle")
    parser.add_argument("--split", choices=["train", "val", "test"], default="test")
    parser.add_argument("--difficulty", choices=["easy", "medium", "hard", "any"], default="any")
    parser.add_argument("--resolution", type=int, default=64, help="pixels per view (default 64)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/render", help="output folder (default outputs/render)")
    parser.add_argument("overrides", nargs="*", help="ImageNav config overrides, e.g. layout.max_rooms=5")


def config_sections() -> list[tuple[str, str, type]]:
    """ImageNav's config, this command's config, for --help."""
    from pipeline.envs.imagenav.config import ImageNavConfig

    return [("ImageNav config fields (ImageNavConfig)", "", ImageNavConfig)]


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from tqdm import tqdm

    from pipeline.config import ConfigError, load_config, route_overrides, save_config
    from pipeline.envs import IMAGENAV_ID
    from pipeline.envs.imagenav.config import ImageNavConfig
    from pipeline.envs.imagenav.scripted import GeodesicFollower, RandomWalker
    from pipeline.envs.imagenav.topdown import plot_panoramas, plot_topdown

    if args.episodes < 1:
        raise ConfigError(f"--episodes={args.episodes} must be at least 1")
    overrides = [f"split={args.split}", f"difficulty={args.difficulty}", f"resolution={args.resolution}"]
    config = load_config(ImageNavConfig, overrides=overrides + route_overrides(args.overrides, ImageNavConfig, None))
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create output folder {out}: {exc.strerror}; pick a writable --out") from None
    save_config(config, out / "config.yaml")
    env = gym.make(IMAGENAV_ID, config=config)
    policy = GeodesicFollower(env) if args.policy == "oracle" else RandomWalker(seed=args.seed)
    summary = []
    for i in tqdm(range(args.episodes), desc="episodes", unit="ep"):
        obs, info = env.reset(seed=args.seed + i)
        frames, path, done = [obs["rgb"]], [info["pose"][:2]], False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            frames.append(obs["rgb"])
            path.append(info["pose"][:2])
            done = terminated or truncated
        apt = env.unwrapped.apartment
        fig, ax = plt.subplots(figsize=(6, 5))
        title = (
            f"{info['episode_id']}  {info['difficulty']}  d0={info['geodesic_start_distance']:.2f} m  "
            f"{'success' if info['success'] else 'failure'}  SPL={info['spl']:.2f}"
        )
        plot_topdown(ax, apt, np.array(path), start=info["start_pose"], goal=info["goal_pose"], title=title)
        fig.savefig(out / f"episode_{i:02d}_map.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        picks = sorted({0, len(frames) // 3, 2 * len(frames) // 3, len(frames) - 1})
        fig = plot_panoramas(obs["goal"], [(t, frames[t]) for t in picks], env.unwrapped.room_types)
        fig.savefig(out / f"episode_{i:02d}_panoramas.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
        summary.append({k: info[k] for k in ("episode_id", "difficulty", "success", "spl", "steps", "path_length")})
        summary[-1]["geodesic_start_distance"] = info["geodesic_start_distance"]
    env.close()
    (out / "episodes.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {len(summary)} episodes (maps and panoramas) to {out}/")
    return 0
