"""The 2-D grids of many ImageNav worlds at once, so that ImageNav's rules (:mod:`.rules`: collisions, geodesic
look-ups, the oracle's action) and the room labels of every world are array operations. The native vector env
(:mod:`.vector`) holds one for all its worlds, the single env one of N = 1.

Each world's grids (navigable cells, its goal's geodesic field, walls, room ids) sit in padded ``(N, rows,
cols)`` arrays; indices are clipped to each world's own grid, as :meth:`Apartment.to_cell` clips to its
apartment's, so padding is never read.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.envs.imagenav.cells import to_cells
from pipeline.envs.imagenav.geodesic import GeodesicField

MAX_ROOMS = 16  # LayoutConfig allows at most 16 rooms
RAY_CHUNK = 512  # worlds per block of the room-label ray march, which holds (worlds, 4, samples) arrays


class WorldGrids:
    """Grids of ``num_worlds`` worlds on one cell size; :meth:`set_world` loads a world's scene and goal."""

    def __init__(self, num_worlds: int, cell_size: float):
        self.num_worlds = num_worlds
        self.cell_size = float(cell_size)  # metres per grid cell
        self.rows = np.ones(num_worlds, np.int64)  # each world's own grid shape
        self.cols = np.ones(num_worlds, np.int64)
        self.width = np.zeros(num_worlds)  # each apartment's size in metres
        self.height = np.zeros(num_worlds)
        self.ray_samples = np.zeros(num_worlds, np.int64)  # len(ray_steps(apt)) per world
        self.navigable = np.zeros((num_worlds, 1, 1), bool)
        self.geodesic = np.full((num_worlds, 1, 1), np.inf)
        self.walls = np.zeros((num_worlds, 1, 1), bool)
        self.room_ids = np.full((num_worlds, 1, 1), -1, np.int64)
        self.room_types = np.zeros((num_worlds, MAX_ROOMS), np.int64)
        self.num_rooms = np.ones(num_worlds, np.int64)
        self.ray_steps = np.zeros(0)

    def _grow(self, rows: int, cols: int) -> None:
        """Widen the padded arrays to hold a grid of ``rows`` x ``cols``."""
        r, c = max(rows, self.navigable.shape[1]), max(cols, self.navigable.shape[2])
        if (r, c) == self.navigable.shape[1:]:
            return
        for name, fill in (("navigable", False), ("geodesic", np.inf), ("walls", False), ("room_ids", -1)):
            old = getattr(self, name)
            new = np.full((self.num_worlds, r, c), fill, old.dtype)
            new[:, : old.shape[1], : old.shape[2]] = old
            setattr(self, name, new)

    def set_world(self, i: int, scene, field: GeodesicField | None, ray_steps: np.ndarray) -> None:
        """World ``i`` now plays in ``scene`` (a :class:`pipeline.envs.imagenav.env.Scene`) towards ``field``'s
        goal (None: no goal, for room labels alone); ``ray_steps`` is the scene's room-label ray sampling
        (``env.ray_steps``)."""
        apt = scene.apartment
        rows, cols = scene.navigable.shape
        self._grow(rows, cols)
        self.rows[i], self.cols[i] = rows, cols
        self.width[i], self.height[i] = apt.width, apt.height
        for name, grid, fill in (
            ("navigable", scene.navigable, False),
            ("geodesic", field.distance if field is not None else np.inf, np.inf),
            ("walls", apt.wall_grid, False),
            ("room_ids", apt.room_grid, -1),
        ):
            slot = getattr(self, name)[i]
            slot.fill(fill)
            slot[:rows, :cols] = grid
        self.room_types[i, : len(apt.rooms)] = [room.type_id for room in apt.rooms]
        self.num_rooms[i] = len(apt.rooms)
        self.ray_samples[i] = len(ray_steps)
        if len(ray_steps) > len(self.ray_steps):  # np.arange of one step: every scene's samples prefix the longest
            self.ray_steps = ray_steps

    # ---- look-ups (``w``: world index of each point, broadcast against x and y) ---------------------------
    def cells(self, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cells of the points on each one's world's own grid (:func:`.cells.to_cells`)."""
        return to_cells(x, y, self.cell_size, self.rows[w], self.cols[w])

    def geodesic_at(self, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
        rows, cols = self.cells(x, y, w)
        return self.geodesic[w, rows, cols]

    def view_room_types(self, pose: np.ndarray) -> np.ndarray:
        """Scene.view_room_types for every world: (N, 4) room type ids, in blocks of :data:`RAY_CHUNK` worlds."""
        out = np.empty((len(pose), 4), np.int64)
        for start in range(0, len(pose), RAY_CHUNK):
            w = np.arange(start, min(start + RAY_CHUNK, len(pose)))
            out[w] = self._view_room_types(pose[w], w)
        return out

    def _view_room_types(self, pose: np.ndarray, w: np.ndarray) -> np.ndarray:
        x, y, yaw = pose[:, 0], pose[:, 1], pose[:, 2]
        angles = yaw[:, None] + np.arange(4) * (math.pi / 2)  # env.view_directions
        steps = self.ray_steps
        px = x[:, None, None] + np.cos(angles)[..., None] * steps
        py = y[:, None, None] + np.sin(angles)[..., None] * steps
        ww = w[:, None, None]
        rows, cols = self.cells(px, py, ww)
        index = np.arange(len(steps))
        limit = self.ray_samples[w][:, None, None]
        hit = self.walls[ww, rows, cols] & (index < limit)
        first = np.where(hit.any(-1), hit.argmax(-1), limit[..., 0])  # env.ray_rooms: the first wall sample
        ids = self.room_ids[ww, rows, cols]
        seen = (index < first[..., None]) & (ids >= 0)
        last = len(steps) - 1 - seen[..., ::-1].argmax(-1)  # the last room sample before the wall
        looked = np.take_along_axis(ids, last[..., None], -1)[..., 0]
        r0, c0 = self.cells(x, y, w)
        own = self.room_ids[w, r0, c0][:, None]  # Apartment.room_at: no room sample, the agent's own room
        room = np.where(seen.any(-1), looked, own)
        room = np.where(room < 0, room + self.num_rooms[w][:, None], room)  # a doorway's -1 is rooms[-1] there
        return np.take_along_axis(self.room_types[w], room, 1)
