"""IceMaze paths on both hallway layouts: the scripted reference policies' (simulated here), a trained run's
(from its stored poses), and the top-down plot of them (also the README picture, bench/bench_icemaze.py)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.envs.icemaze import IceMazeConfig, IceMazeEnv
from pipeline.envs.icemaze.maze import MazeLayout
from pipeline.envs.icemaze.scripted import AdaptiveHallwayPolicy, FixedHallwayPolicy, run_episode
from pipeline.report.backend import pyplot
from pipeline.report.episodes import episode_path
from pipeline.store import RolloutDataset


@dataclass
class IceMazePath:
    """One IceMaze episode drawn on the maze: who played it, the layout, the path and how it ended."""

    label: str
    icy_hallway: str
    path: np.ndarray  # (N, 2) x, y
    termination: str
    steps: int


def scripted_icemaze_paths(seed: int = 0) -> list[IceMazePath]:
    """The two scripted reference policies on both layouts (the README picture's episodes, one seed).

    The policies steer from the privileged pose only, so the sensors are made tiny: the paths are the same and the
    four episodes cost seconds.
    """

    env = IceMazeEnv(
        rgb_height=8, rgb_width=8, depth_height=8, depth_width=8, lidar_channels=2, lidar_azimuths=8, occupancy_size=8
    )
    policies = {
        "adaptive (turns back when stuck)": AdaptiveHallwayPolicy(env.layout),
        "always right": FixedHallwayPolicy(env.layout, hallway="right"),
    }
    out = []
    try:
        for icy in ("left", "right"):
            for label, policy in policies.items():
                result = run_episode(env, policy, seed, {"icy_hallway": icy})
                out.append(IceMazePath(label, icy, result.path, result.termination, result.steps))
    finally:
        env.close()
    return out


def stored_icemaze_paths(dataset: str | Path, label: str, **filters: Any) -> list[IceMazePath]:
    """The first stored episode of each layout in an IceMaze dataset (a trained agent's, from its poses);
    ``filters`` are those of ``RolloutDataset.shards``."""

    out: dict[str, IceMazePath] = {}
    for ep in RolloutDataset.open(dataset).episodes(fields=["observation.state"], **filters):
        icy = str(ep.meta.get("icy_hallway"))
        if icy in out:
            continue
        poses = episode_path(ep)
        out[icy] = IceMazePath(label, icy, poses[:, :2], str(ep.meta.get("termination", "?")), len(ep))
        if len(out) == 2:
            break
    return [out[k] for k in sorted(out)]


def plot_icemaze_paths(paths: list[IceMazePath], path: str | Path | None = None):
    """The maze from above, one panel per layout: walls, both ramps (the icy one blue), start, goal and paths.

    Also draws the README picture (bench/bench_icemaze.py).
    """
    from matplotlib.patches import Circle, Rectangle

    plt = pyplot()
    layout, goal_radius = MazeLayout(), IceMazeConfig().goal_radius
    fig, axes = plt.subplots(1, 2, figsize=(9, 5.6), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = list(dict.fromkeys(p.label for p in paths))
    for ax, icy in zip(axes, ("left", "right"), strict=True):
        for wall in layout.walls():
            ax.add_patch(Rectangle((wall.x - wall.hx, wall.y - wall.hy), 2 * wall.hx, 2 * wall.hy, color="0.35"))
        low, high = layout.ramp_span()
        for hallway, x in layout.hallway_x.items():
            colour = "tab:blue" if hallway == icy else "tab:olive"
            label = "icy ramp (mu 0.05)" if hallway == icy else "dry ramp"
            ax.add_patch(
                Rectangle((x - layout.hall / 2, low), layout.hall, high - low, color=colour, alpha=0.25, label=label)
            )
        ax.add_patch(Circle(layout.goal, goal_radius, color="tab:red", alpha=0.6, label="goal"))
        for p in (p for p in paths if p.icy_hallway == icy):
            colour = colours[(labels.index(p.label) + 2) % len(colours)]
            ax.plot(*p.path.T, color=colour, lw=2, label=f"{p.label}: {p.termination}, {p.steps} steps")
            ax.plot(*p.path[-1], "o", color=colour)
        ax.plot(*layout.start[:2], "k^", ms=9, label="start")
        ax.set(xlim=(-0.3, layout.width + 0.3), ylim=(-0.3, layout.height + 0.3), aspect="equal")
        ax.set_title(f"{icy} hallway icy")
        ax.legend(loc="center", fontsize=7, framealpha=0.9)
    fig.suptitle("IceMaze from above (x, y in metres)")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig
