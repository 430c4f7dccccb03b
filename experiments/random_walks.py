"""What a blind random walker earns on CPU-scale ImageNav: the exploration problem PPO starts from.

For each band of start distances and each STOP probability, a walker that picks STOP with probability p and
MOVE_FORWARD / TURN_LEFT / TURN_RIGHT uniformly otherwise plays ``--episodes`` training episodes (2-3-room
apartments, 100-step limit, as configs/train/cpu_*.yaml). The table gives its success rate, how often it came
within the 1 m success radius at all, its episode length, and its mean return under the dense and the sparse
reward. An untrained agent is such a walker (p = 0.25, or lower with ``model.stop_logit_bias``), so the returns
say which way PPO's first updates push STOP.

Run: MUJOCO_GL=egl .venv/bin/python experiments/random_walks.py [--episodes 200]
(The walkers are blind, so the panoramas are replaced by blank images: only the dynamics and the geodesic
distances are computed, about 10x faster than rendering.)
"""

from __future__ import annotations

import argparse

import numpy as np
from tqdm import tqdm

import pipeline  # noqa: F401
from pipeline.envs.imagenav.env import ImageNavEnv, Scene
from pipeline.envs.imagenav.scripted import RandomWalker

CPU_SCALE = {"difficulty": "easy", "max_steps": 100, "layout": {"min_rooms": 2, "max_rooms": 3}, "split": "train"}


def walk(env: ImageNavEnv, policy: RandomWalker, episodes: int) -> dict[str, float]:
    """Play ``episodes`` episodes; dense return is summed from the env, sparse from the same outcomes."""
    success, visited, lengths, dense = [], [], [], []
    for seed in range(episodes):
        _, info = env.reset(seed=seed)
        near, total, steps = False, 0.0, 0
        done = False
        while not done:
            near = near or info["geodesic_distance"] <= env.config.success_distance
            _, reward, terminated, truncated, info = env.step(policy.act())
            total += reward
            steps += 1
            done = terminated or truncated
        success.append(info["success"])
        visited.append(near)
        lengths.append(steps)
        dense.append(total)
    sr, length = float(np.mean(success)), float(np.mean(lengths))
    sparse = env.config.success_reward * sr + env.config.slack_reward * length
    return {
        "sr": sr,
        "visited": float(np.mean(visited)),
        "length": length,
        "dense": float(np.mean(dense)),
        "sparse": sparse,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--stop", type=float, nargs="+", default=[0.25, 0.1, 0.04, 0.01])
    args = parser.parse_args()
    Scene.render = lambda self, x, y, yaw, eye_height: np.zeros((4, 8, 8, 3), np.uint8)  # blind walkers
    bands = [(1.5, 3.0), (1.0, 3.0), (1.0, 2.0)]
    rows = []
    for band, p in tqdm([(b, p) for b in bands for p in args.stop], desc="walkers", unit="cfg"):
        env = ImageNavEnv({**CPU_SCALE, "resolution": 8, "start_distance": list(band)})
        policy = RandomWalker(seed=0, probs=(p, *[(1 - p) / 3] * 3))
        rows.append((band, p, walk(env, policy, args.episodes)))
        env.close()
    print(f"\n{args.episodes} training episodes per row, 2-3-room apartments, 100-step limit\n")
    print("| start band (m) | P(STOP) | SR | came within 1 m | length | dense return | sparse return |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for (lo, hi), p, r in rows:
        print(
            f"| {lo}-{hi} | {p:.2f} | {r['sr']:.3f} | {r['visited']:.3f} | {r['length']:.1f} | "
            f"{r['dense']:+.3f} | {r['sparse']:+.3f} |"
        )


if __name__ == "__main__":
    main()
