"""How much command noise the IceMaze trot gait takes before the robot falls: the scale a Gaussian policy may start at.

Each episode commands a steady walk (vx 0.3 m/s) plus i.i.d. Gaussian noise of standard deviation ``std`` on all
three command components, drawn anew at every 0.75 s step (what a Gaussian policy with a constant ``log_std``
does); commands are clipped to the env's box as usual. The table gives the share of episodes in which the
robot fell within ``--steps`` steps and the median step of the fall. A policy head started at log std 0
(std 1) is far past the limit, which is why ``model.init_log_std`` exists.

    MUJOCO_GL=egl .venv/bin/python bench/icemaze_command_noise.py [--episodes 8] [--steps 40]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import pipeline  # noqa: F401


def falls(env, std: float, episodes: int, steps: int, seed: int) -> list[int | None]:
    """Step of the first fall per episode (None: did not fall)."""
    rng = np.random.default_rng(seed)
    out: list[int | None] = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        fell = None
        for t in range(steps):
            action = np.array([0.3, 0.0, 0.0]) + std * rng.standard_normal(3)
            _, _, terminated, truncated, info = env.step(action)
            if info["fell"]:
                fell = t + 1
                break
            if terminated or truncated:
                break
        out.append(fell)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--std", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.37, 0.5, 1.0])
    args = parser.parse_args()
    env = gym.make("navpipe/IceMaze-v0", max_steps=args.steps)
    print(f"\n{args.episodes} episodes per row, at most {args.steps} steps, command vx 0.3 m/s + noise\n")
    print("| noise std (log std) | fell | median step of the fall |")
    print("|---:|---:|---:|")
    for std in args.std:
        steps = falls(env, std, args.episodes, args.steps, seed=0)
        fallen = [s for s in steps if s is not None]
        median = f"{np.median(fallen):.0f}" if fallen else "-"
        log_std = f"{np.log(std):.2f}" if std > 0 else "-inf"
        print(f"| {std:.2f} ({log_std}) | {len(fallen)}/{len(steps)} | {median} |")
    env.close()


if __name__ == "__main__":
    main()
