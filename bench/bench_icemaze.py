"""IceMaze benchmark: env steps per second at the default and at the seed's sensor resolution, and with the camera
images off (``render_images=False``, for policies that do not look), split into physics (trot gait + MuJoCo),
rendering (RGB + depth) and ray casting (LiDAR -> occupancy grid).

    MUJOCO_GL=egl .venv/bin/python bench/bench_icemaze.py              # speed table
    MUJOCO_GL=egl .venv/bin/python bench/bench_icemaze.py --configs default images_off --steps 200
    MUJOCO_GL=egl .venv/bin/python bench/bench_icemaze.py --policies 30  # reference policies + docs/img picture

Timings on shared machines are noisy, so each configuration's stages are timed inside the same steps, and the
table gives every stage as a share of that configuration's step as well as in milliseconds.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from pipeline.envs.icemaze import IceMazeEnv  # noqa: E402
from pipeline.envs.icemaze.scripted import AdaptiveHallwayPolicy, FixedHallwayPolicy, run_episode  # noqa: E402

# Short name -> (row label, env overrides).
CONFIGS = {
    "default": ("default (rgb 60x80, depth 45x80)", {}),
    "images_off": ("default, images off (render_images=False)", {"render_images": False}),
    "seed": (
        "seed (rgb 480x640, depth 720x1280)",
        dict(rgb_height=480, rgb_width=640, depth_height=720, depth_width=1280),
    ),
}
PICTURE = Path(__file__).resolve().parents[1] / "docs" / "img" / "icemaze_paths.png"


def time_steps(overrides: dict, steps: int, seed: int = 0) -> dict[str, float]:
    """Seconds per env step, total and by stage, over ``steps`` steps of a fixed random command sequence."""
    env = IceMazeEnv(**overrides)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    env.step(env.action_space.sample())  # first render makes the GL contexts; keep it out of the timing
    for key in env.stage_seconds:
        env.stage_seconds[key] = 0.0
    start = time.perf_counter()
    for _ in range(steps):
        action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - start
    stages = {k: v / steps for k, v in env.stage_seconds.items()}
    physics_steps_per_s = env.config.substeps * steps / env.stage_seconds["physics"]
    env.close()
    return {"step": total / steps, **stages, "other": total / steps - sum(stages.values()), "sim": physics_steps_per_s}


def speed_table(steps: int, configs: list[str]) -> str:
    rows = [
        "| config | env steps/s | ms/step | physics | rendering | ray casting | other | physics steps/s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key in configs:
        name, overrides = CONFIGS[key]
        t = time_steps(overrides, steps)

        def cell(stage: str, t: dict[str, float] = t) -> str:
            return f"{1e3 * t[stage]:.1f} ms ({100 * t[stage] / t['step']:.0f}%)"

        rows.append(
            f"| {name} | {1 / t['step']:.1f} | {1e3 * t['step']:.1f} | {cell('physics')} | {cell('rendering')} "
            f"| {cell('ray_casting')} | {cell('other')} | {t['sim']:.0f} |"
        )
    return "\n".join(rows)


def evaluate_policies(episodes: int) -> str:
    """Success rates of both reference policies; draws both policies' paths over the maze for the README."""
    env = IceMazeEnv(render_mode="rgb_array")
    adaptive = AdaptiveHallwayPolicy(env.layout)
    fixed = FixedHallwayPolicy(env.layout, hallway="right")
    runs = {
        "adaptive (both layouts)": [
            run_episode(env, adaptive, s, {"icy_hallway": icy})
            for s in range(episodes // 2)
            for icy in ("left", "right")
        ],
        "always right (random layouts)": [run_episode(env, fixed, s) for s in range(100, 100 + episodes)],
    }
    rows = ["| policy | episodes | success | mean steps (successes) | endings |", "|---|---:|---:|---:|---|"]
    for name, results in runs.items():
        wins = [r for r in results if r.success]
        endings = ", ".join(
            f"{e} {sum(r.termination == e for r in results)}" for e in sorted({r.termination for r in results})
        )
        mean_steps = np.mean([r.steps for r in wins]) if wins else float("nan")
        rows.append(f"| {name} | {len(results)} | {len(wins) / len(results):.0%} | {mean_steps:.0f} | {endings} |")
    draw_paths(env, runs)
    env.close()
    return "\n".join(rows)


def draw_paths(env: IceMazeEnv, runs: dict) -> None:
    """The README picture: one episode of each policy per layout, drawn by the report's maze plot."""
    from pipeline.report import IceMazePath, plot_icemaze_paths

    paths = []
    for name, results in (
        ("adaptive", runs["adaptive (both layouts)"]),
        ("always right", runs["always right (random layouts)"]),
    ):
        for icy in ("left", "right"):
            episode = next(r for r in results if r.icy_hallway == icy)
            paths.append(IceMazePath(name, icy, episode.path, episode.termination, episode.steps))
    PICTURE.parent.mkdir(parents=True, exist_ok=True)
    fig = plot_icemaze_paths(paths, PICTURE)
    fig.suptitle("IceMaze from above: scripted policies' paths (x, y in metres)")
    fig.savefig(PICTURE, dpi=110)
    print(f"wrote {PICTURE}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=40, help="env steps timed per config")
    parser.add_argument("--configs", nargs="+", choices=list(CONFIGS), default=list(CONFIGS), help="rows to time")
    parser.add_argument("--policies", type=int, default=0, help="also evaluate the reference policies on N episodes")
    args = parser.parse_args()
    print(f"# IceMaze benchmark, {time.strftime('%Y-%m-%d')}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, MUJOCO_GL={os.environ['MUJOCO_GL']}")  # fmt: skip
    print(speed_table(args.steps, args.configs))
    if args.policies:
        print()
        print(evaluate_policies(args.policies))


if __name__ == "__main__":
    main()
