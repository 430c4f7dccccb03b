"""ImageNav env throughput against the bare MuJoCo render of the same 4 views, measured in the same run.

Run: MUJOCO_GL=egl .venv/bin/python bench/bench_imagenav.py [--seconds 6]
Prints panoramic steps/s for: the bare multi-camera render (4 views tiled, one read-back), the env in one process
with random actions (interleaved step by step with the bare render of the same views, so the ratio is the env's
own overhead), and the env over both cores
(AsyncVectorEnv, one env per core). Ratios are within this run; the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np
from timing import vector_steps_per_second

import pipeline  # noqa: F401
from pipeline.envs import IMAGENAV_ID
from pipeline.envs.imagenav.env import Scene

NO_STOP = (0.0, 1 / 3, 1 / 3, 1 / 3)  # random walks that never end early: steps, not resets, are measured
UNIFORM = (0.25, 0.25, 0.25, 0.25)


def random_poses(scene: Scene, n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    rows, cols = np.nonzero(scene.navigable)
    picks = rng.integers(len(rows), size=n)
    xs, ys = scene.apartment.to_world(rows[picks], cols[picks])
    return [(float(x), float(y), float(rng.uniform(-math.pi, math.pi))) for x, y in zip(xs, ys, strict=True)]


def bench_env_and_bare(resolution: int, seconds: float, probs: tuple[float, ...]) -> tuple[float, float]:
    """Env steps and the bare render of the same 4 views at the same pose, interleaved step by step.

    Interleaving gives both the same scenes and the same share of a noisy machine, so their ratio is the
    env's own overhead (geodesic lookups, collision checks, room labels, info) and nothing else.
    """
    env = gym.make(IMAGENAV_ID, config={"resolution": resolution}).unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(20):  # warm-up: GL context, shaders, first scenes
        env.step(int(rng.choice(4, p=probs)))
    n, t_env, t_bare, t0 = 0, 0.0, 0.0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a = time.perf_counter()
        _, _, terminated, truncated, info = env.step(int(rng.choice(4, p=probs)))
        b = time.perf_counter()
        env.scene.render(*info["pose"], env.config.eye_height)
        t_env, t_bare, n = t_env + b - a, t_bare + time.perf_counter() - b, n + 1
        if terminated or truncated:
            a = time.perf_counter()
            env.reset()
            t_env += time.perf_counter() - a  # resets (goal render, geodesic field, scene switch) count
    env.close()
    return n / t_env, n / t_bare


def bench_vector(resolution: int, seconds: float, num_envs: int, probs: tuple[float, ...]) -> float:
    fns = [lambda: gym.make(f"pipeline:{IMAGENAV_ID}", config={"resolution": resolution}) for _ in range(num_envs)]
    venv = gym.vector.AsyncVectorEnv(fns, context="spawn")  # autoreset: finished envs reset on the next step
    rate = vector_steps_per_second(venv, probs, seconds, warmup=10)
    venv.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 128])
    args = parser.parse_args()
    print(
        f"# ImageNav throughput, {time.strftime('%Y-%m-%d')}, {platform.node()}, {os.cpu_count()} CPUs, "
        f"MUJOCO_GL={os.environ['MUJOCO_GL']}, mujoco {mujoco.__version__}"
    )
    rows = []
    for res in args.resolutions:
        env_rate, bare = bench_env_and_bare(res, args.seconds, NO_STOP)
        env_uniform, bare_uniform = bench_env_and_bare(res, args.seconds, UNIFORM)
        vec = bench_vector(res, args.seconds, 2, NO_STOP)
        rows.append((res, bare, env_rate, env_uniform, bare_uniform, vec))
    print(
        "| views | bare render, same views | env, 1 proc | env / bare | env, uniform incl. STOP | its env / bare "
        "| env, 2 procs (AsyncVectorEnv) |"
    )
    print("|---|---|---|---|---|---|---|")
    for res, bare, env_rate, env_uniform, bare_uniform, vec in rows:
        print(
            f"| 4x{res}x{res} | {bare:.1f} | {env_rate:.1f} | {env_rate / bare:.2f} | {env_uniform:.1f} | "
            f"{env_uniform / bare_uniform:.2f} | {vec:.1f} |"
        )
    print("panoramic steps (or panoramas) per second; 'env' rows use random actions without STOP unless noted")


if __name__ == "__main__":
    main()
