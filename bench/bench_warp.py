"""Warp against GL for ImageNav: the bare batched render and the whole native vector-env step, side by side.

Run: MUJOCO_GL=egl .venv/bin/python bench/bench_warp.py [--sizes 8 32 128] [--procs 1 2] [--seconds 3]
     [--renderers gl gl-low warp] [--rooms 2 3] [--device cuda] [--json out.json]

Cases, for each renderer (``gl``; ``gl-low``, GL with ``geom_detail: low``; ``warp``), each number of worlds N
and each process count P (P processes run the same case at once, spawned, and their rates add up):

- ``render``: N random poses of one apartment rendered as one batch (``Scene.render_poses``: one Warp launch,
  or N GL renders), panoramas/s;
- ``env``: the native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) with N
  worlds over the training scenes (``--rooms 2 3``: the CPU-scale apartments), random actions without STOP,
  panoramic steps/s (resets included).

The first table row of each renderer is the baseline of its ratios; everything runs in one invocation, so the
ratios share the machine's load. On a GPU machine ``--device cuda`` renders Warp on CUDA (GL renders through
EGL on whatever GPU the driver offers).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from timing import vector_steps_per_second

NO_STOP = (0.0, 1 / 3, 1 / 3, 1 / 3)  # random walks that never stop: steps, not resets, are measured


RENDERERS = {"gl": {"renderer": "gl"}, "gl-low": {"renderer": "gl", "geom_detail": "low"}, "warp": {"renderer": "warp"}}


def _env_values(renderer: str, resolution: int, rooms: tuple[int, int] | None) -> dict:
    """The ImageNav config fields of a case: renderer, geom detail, resolution and the apartments' room counts."""
    values = {"resolution": resolution, **RENDERERS[renderer]}
    if rooms:
        values["layout"] = {"min_rooms": rooms[0], "max_rooms": rooms[1]}
    return values


def _render_case(renderer: str, n: int, seconds: float, device: str, resolution: int, rooms) -> float:
    """Panoramas/s of one apartment's batch of N poses."""
    from pipeline.config import from_dict
    from pipeline.envs.imagenav.config import ImageNavConfig
    from pipeline.envs.imagenav.env import Scene, load_apartment
    from pipeline.envs.render_agreement import random_poses

    cfg = from_dict(ImageNavConfig, _env_values(renderer, resolution, rooms))
    scene = Scene(0, load_apartment(cfg.scene_seed, 0, cfg.layout), cfg, device=device)
    rng = np.random.default_rng(0)
    poses = random_poses(scene.navigable, scene.apartment.cell_size, n, rng)
    scene.render_poses(poses, cfg.eye_height)  # warm-up: GL context or Warp kernels and buffers
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        poses[:, 2] = rng.uniform(-np.pi, np.pi, n)
        scene.render_poses(poses, cfg.eye_height)
        count += n
    rate = count / (time.perf_counter() - start)
    scene.close()
    return rate


def _env_case(renderer: str, n: int, seconds: float, device: str, resolution: int, rooms) -> float:
    """Panoramic steps/s of the native vector env with N worlds."""
    import gymnasium as gym

    import pipeline  # noqa: F401
    from pipeline.envs import IMAGENAV_ID

    config = _env_values(renderer, resolution, rooms)
    envs = gym.make_vec(IMAGENAV_ID, n, vectorization_mode="vector_entry_point", config=config, device=device)
    rate = vector_steps_per_second(envs, NO_STOP, seconds)
    envs.close()
    return rate


CASES = {"render": _render_case, "env": _env_case}


def _run(args: tuple) -> float:
    case, *rest = args
    import torch

    torch.set_num_threads(1)  # one core per process; the env's arrays are numpy
    return CASES[case](*rest)


def measure(
    case: str, renderer: str, n: int, procs: int, seconds: float, device: str, resolution: int, rooms=None
) -> float:
    """The case's rate summed over ``procs`` processes running it at once (one in-process when procs is 1)."""
    job = (case, renderer, n, seconds, device, resolution, rooms)
    if procs == 1:
        return _run(job)
    with mp.get_context("spawn").Pool(procs) as pool:
        return float(sum(pool.map(_run, [job] * procs)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[8, 32, 128])
    parser.add_argument("--procs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--renderers", nargs="+", default=["gl", "warp"], choices=list(RENDERERS))
    parser.add_argument("--rooms", type=int, nargs=2, default=None, help="min and max rooms (CPU scale: 2 3)")
    parser.add_argument("--cases", nargs="+", default=["render", "env"], choices=list(CASES))
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--device", default="cpu", help="where Warp renders: cpu or cuda")
    parser.add_argument("--json", default=None, help="also write the rows here")
    args = parser.parse_args()
    import mujoco

    print(
        f"# ImageNav Warp vs GL, {time.strftime('%Y-%m-%d')}, {platform.node()}, {os.cpu_count()} CPUs, "
        f"device={args.device}, MUJOCO_GL={os.environ['MUJOCO_GL']}, mujoco {mujoco.__version__}, "
        f"4x{args.resolution}x{args.resolution} panoramas, rooms {args.rooms or 'default'}"
    )
    rows = []
    print("| case | renderer | worlds N | processes | per second | vs first row of its case and renderer |")
    print("|---|---|---|---|---|---|")
    for case in args.cases:
        for renderer in args.renderers:
            base = None
            for procs in args.procs:
                for n in args.sizes:
                    rate = measure(case, renderer, n, procs, args.seconds, args.device, args.resolution, args.rooms)
                    base = base or rate
                    rows.append({"case": case, "renderer": renderer, "n": n, "procs": procs, "rate": rate})
                    print(f"| {case} | {renderer} | {n} | {procs} | {rate:.1f} | {rate / base:.2f} |", flush=True)
    print("render: panoramas/s of one apartment's batch; env: panoramic steps/s of the native vector env")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": args.device, "resolution": args.resolution, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
