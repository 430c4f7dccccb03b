"""Geodesic distance to a goal over the navigable grid, by fast marching (scikit-fmm).

One field per goal, computed once per episode (30-55 ms on a 5 cm grid of a 20 m apartment, docs/ARCHITECTURE.md
section 6);
every later query is an O(1) lookup. Cells the goal cannot be reached from hold ``inf``.
"""

from __future__ import annotations

import numpy as np
import skfmm
from scipy import ndimage

from pipeline.envs.imagenav.cells import to_cells


class GeodesicField:
    """Distances (metres) from every navigable cell to one goal point."""

    def __init__(self, navigable: np.ndarray, goal_xy: tuple[float, float], cell_size: float):
        self.cell_size = cell_size  # metres per grid cell
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        self.distance = geodesic_distance_grid(navigable, self.goal, cell_size)

    def __call__(self, x: float, y: float) -> float:
        row, col = to_cells(x, y, self.cell_size, *self.distance.shape)
        return float(self.distance[row, col])


def geodesic_distance_grid(navigable: np.ndarray, goal_xy: tuple[float, float], cell_size: float) -> np.ndarray:
    """Fast-marching distance from ``goal_xy`` through ``navigable`` cells; ``inf`` elsewhere."""
    rows, cols = navigable.shape
    goal_row, goal_col = int(goal_xy[1] / cell_size), int(goal_xy[0] / cell_size)
    if not (0 <= goal_row < rows and 0 <= goal_col < cols) or not navigable[goal_row, goal_col]:
        raise ValueError(f"goal {goal_xy} is not on a navigable cell")
    # Only the connected component of the goal can reach it; everything else is masked out.
    labels, _ = ndimage.label(navigable)
    reachable = labels == labels[goal_row, goal_col]
    ys = (np.arange(rows) + 0.5) * cell_size
    xs = (np.arange(cols) + 0.5) * cell_size
    euclid = np.hypot(xs[None, :] - goal_xy[0], ys[:, None] - goal_xy[1])
    # The zero level set is a small circle around the goal, so the march starts at the exact goal point.
    r0 = 1.5 * cell_size
    out = np.full((rows, cols), np.inf)
    inside = euclid <= r0
    if not (reachable & ~inside).any():  # a pocket no larger than that circle: no level set to march from
        out[reachable] = euclid[reachable]
        return out
    phi = np.ma.MaskedArray(euclid - r0, mask=~reachable)
    marched = skfmm.distance(phi, dx=cell_size)
    values = np.asarray(marched.filled(np.inf)) + r0
    values[inside] = euclid[inside]
    out[reachable] = values[reachable]
    return out
