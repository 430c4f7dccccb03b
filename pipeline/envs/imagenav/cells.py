"""Which grid cell a point in metres falls in: the one rule every grid look-up of ImageNav follows.

Truncate x / cell_size and y / cell_size toward zero, then clip to the grid, so a point on or past an
apartment's edge reads its border cell. The apartment (:meth:`.Apartment.to_cell`), a goal's geodesic field, the
worlds' grids of the rules (:class:`.WorldGrids`) and the room-label rays all look cells up here, so none of them
can disagree with another about where a point is.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def to_cells(
    x: ArrayLike, y: ArrayLike, cell_size: float, rows: ArrayLike, cols: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """(row, col) int64 arrays of the points (x, y), on grids of ``rows`` x ``cols`` cells (broadcast, so each
    point may be on a grid of its own)."""
    row = np.clip((np.asarray(y, np.float64) / cell_size).astype(np.int64), 0, np.asarray(rows) - 1)
    col = np.clip((np.asarray(x, np.float64) / cell_size).astype(np.int64), 0, np.asarray(cols) - 1)
    return row, col
