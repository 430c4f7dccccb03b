"""Regenerate the ImageNav pictures in docs/img/ that the README shows.

Run: MUJOCO_GL=egl .venv/bin/python scripts/readme_figures.py
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import pipeline  # noqa: F401
from pipeline.envs.imagenav.env import ImageNavConfig, ImageNavEnv, Scene, load_apartment
from pipeline.envs.imagenav.rooms import ROOM_TYPES
from pipeline.envs.imagenav.scripted import GeodesicFollower
from pipeline.envs.imagenav.topdown import plot_topdown

OUT = Path(__file__).resolve().parents[1] / "docs" / "img"


def room_gallery(resolution: int = 128) -> None:
    """One panorama per room type, taken a metre into the room from its centre, facing its longer side."""
    cfg = ImageNavConfig(resolution=resolution)
    found: dict[str, np.ndarray] = {}
    for scene_id in range(20):
        apt = load_apartment(cfg.scene_seed, scene_id, cfg.layout)
        scene = Scene(scene_id, apt, cfg)
        for room in apt.rooms:
            if room.type in found:
                continue
            x, y = room.centre
            yaw = 0.0 if room.x1 - room.x0 < room.y1 - room.y0 else math.pi / 2
            found[room.type] = scene.render(x, y, yaw, cfg.eye_height)
        scene.close()
        if len(found) == len(ROOM_TYPES):
            break
    fig, axes = plt.subplots(len(found), 1, figsize=(8, 2.0 * len(found)))
    for ax, name in zip(axes, [t for t in ROOM_TYPES if t in found], strict=True):
        ax.imshow(np.concatenate(list(found[name]), axis=1))
        ax.set_ylabel(name.replace("_", " "), rotation=0, ha="right", va="center")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(OUT / "imagenav_rooms.png", dpi=90, bbox_inches="tight")
    plt.close(fig)


def oracle_map() -> None:
    env = ImageNavEnv({"split": "test", "episode_set": "test-v1"})
    policy = GeodesicFollower(env)
    _, info = env.reset(options={"episode_index": 9})
    path, done = [info["pose"][:2]], False
    while not done:
        _, _, terminated, truncated, info = env.step(policy.act())
        path.append(info["pose"][:2])
        done = terminated or truncated
    fig, ax = plt.subplots(figsize=(6, 5))
    title = f"oracle, {info['difficulty']}: d0={info['geodesic_start_distance']:.1f} m, SPL={info['spl']:.2f}"
    plot_topdown(ax, env.apartment, np.array(path), info["start_pose"], info["goal_pose"], title=title)
    fig.savefig(OUT / "imagenav_topdown.png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    env.close()


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    room_gallery()
    oracle_map()
    print(f"wrote {OUT}/imagenav_rooms.png and imagenav_topdown.png")
