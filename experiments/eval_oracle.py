"""SR and SPL of the reference policies on the shipped ImageNav test episode set, by difficulty.

Run: MUJOCO_GL=egl .venv/bin/python experiments/eval_oracle.py [--policy oracle|random] [--resolution 16]
(The policies do not look at the images, so a small resolution gives the same numbers faster.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from tqdm import tqdm

import pipeline  # noqa: F401
from pipeline.envs.imagenav.env import ImageNavEnv
from pipeline.envs.imagenav.episodes import DIFFICULTIES
from pipeline.envs.imagenav.scripted import GeodesicFollower, RandomWalker


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", choices=["oracle", "random"], default="oracle")
    parser.add_argument("--resolution", type=int, default=16)
    args = parser.parse_args()
    env = ImageNavEnv({"resolution": args.resolution, "split": "test", "episode_set": "test-v1"})
    policy = GeodesicFollower(env) if args.policy == "oracle" else RandomWalker(seed=0)
    results: dict[str, list] = {d: [] for d in DIFFICULTIES}
    for index in tqdm(range(len(env.episode_source.episode_set)), desc=f"{args.policy} on test-v1", unit="ep"):
        obs, info = env.reset(options={"episode_index": index})
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, info))
            done = terminated or truncated
        results[info["difficulty"]].append((info["success"], info["spl"], info["steps"]))
    env.close()
    print(f"# {args.policy} on test-v1, {time.strftime('%Y-%m-%d')}")
    print("| difficulty | episodes | SR | SPL | mean steps |\n|---|---|---|---|---|")
    every = []
    for difficulty, rows in results.items():
        r = np.array(rows, dtype=float)
        every.append(r)
        print(f"| {difficulty} | {len(r)} | {r[:, 0].mean():.3f} | {r[:, 1].mean():.3f} | {r[:, 2].mean():.1f} |")
    r = np.concatenate(every)
    print(f"| overall | {len(r)} | {r[:, 0].mean():.3f} | {r[:, 1].mean():.3f} | {r[:, 2].mean():.1f} |")


if __name__ == "__main__":
    main()
