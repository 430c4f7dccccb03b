"""Top-down maps of an apartment: rooms coloured by type, furniture, walls, and optionally a path.

``topdown_raster`` gives a plain RGB array (for MCAP grids, notebooks, quick looks); ``plot_topdown`` draws it on
a matplotlib axis with the path, start, goal and a legend of room types, for reports and the README.
"""

from __future__ import annotations

import numpy as np

from pipeline.envs.imagenav.apartment import Apartment
from pipeline.envs.imagenav.rooms import MAP_COLOURS, ROOM_TYPES


def topdown_raster(apt: Apartment) -> np.ndarray:
    """(rows, cols, 3) uint8 image, row 0 at y = 0 (use ``origin='lower'`` to show it)."""
    image = np.full((*apt.shape, 3), 255, np.uint8)
    for room in apt.rooms:
        image[apt.room_grid == room.id] = (np.array(MAP_COLOURS[room.type]) * 255).astype(np.uint8)
    furniture = apt.obstacle_grid & ~apt.wall_grid
    image[furniture] = (image[furniture] * 0.45).astype(np.uint8)
    image[apt.wall_grid] = (40, 40, 40)
    return image


def plot_topdown(
    ax,
    apt: Apartment,
    path: np.ndarray | None = None,
    start: tuple | None = None,
    goal: tuple | None = None,
    legend: bool = True,
    title: str | None = None,
):
    """Draw the map in metres; ``path`` is an (N, 2+) array of x, y positions."""
    import matplotlib.patches as mpatches

    ax.imshow(
        topdown_raster(apt),
        origin="lower",
        extent=(0, apt.shape[1] * apt.cell_size, 0, apt.shape[0] * apt.cell_size),
    )
    if path is not None and len(path):
        path = np.asarray(path)
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:blue", lw=2, label="path")
    if start is not None:
        ax.plot(start[0], start[1], "o", color="tab:green", ms=9, mec="k", label="start")
        if len(start) > 2:
            ax.arrow(start[0], start[1], 0.5 * np.cos(start[2]), 0.5 * np.sin(start[2]), width=0.04, color="k")
    if goal is not None:
        ax.plot(goal[0], goal[1], "*", color="tab:red", ms=16, mec="k", label="goal")
    ax.set_xlim(0, apt.shape[1] * apt.cell_size)  # arrows and markers must not widen the map
    ax.set_ylim(0, apt.shape[0] * apt.cell_size)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    if legend:
        present = [t for t in ROOM_TYPES if t in {r.type for r in apt.rooms}]
        handles = [mpatches.Patch(color=MAP_COLOURS[t], label=t.replace("_", " ")) for t in present]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    return ax


def plot_panoramas(goal: np.ndarray, frames: list[tuple[int, np.ndarray]], room_types: list[str] | None = None):
    """A sheet with the goal panorama on top and observation panoramas (step, (4, H, W, 3)) below it."""
    import matplotlib.pyplot as plt

    rows = [("goal", goal)] + [(f"t={t}", pano) for t, pano in frames]
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 2.1 * len(rows)))
    for ax, (label, pano) in zip(np.atleast_1d(axes), rows, strict=True):
        ax.imshow(np.concatenate(list(pano), axis=1))
        ax.set_ylabel(label, rotation=0, ha="right", va="center")
        width = pano.shape[2]
        ax.set_xticks([width * (k + 0.5) for k in range(4)], ["0°", "90°", "180°", "270°"], fontsize=7)
        ax.set_yticks([])
    fig.tight_layout()
    return fig
