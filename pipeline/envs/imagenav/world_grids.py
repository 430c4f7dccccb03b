"""The 2-D grids of many ImageNav worlds at once, so that collision checks, geodesic look-ups, the oracle's action
and the room labels of every world are array operations (the native vector env, :mod:`.vector`).

Each world's grids (navigable cells, its goal's geodesic field, walls, room ids) sit in padded ``(N, rows,
cols)`` arrays; indices are clipped to each world's own grid, exactly as the single env clips to its
apartment's, so padding is never read. Every formula repeats the single env's floating-point operations in the
same order (:class:`pipeline.envs.imagenav.env.ImageNavEnv`, :mod:`.oracle`), so the same poses give the same
moves, distances, labels and oracle actions (tests/test_vector_env.py compares them step by step).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.geodesic import GeodesicField

MAX_ROOMS = 16  # LayoutConfig allows at most 16 rooms
RAY_CHUNK = 512  # worlds per block of the room-label ray march, which holds (worlds, 4, samples) arrays


class WorldGrids:
    """Grids of ``num_worlds`` worlds on one grid resolution; :meth:`set_world` loads a world's scene and goal."""

    def __init__(self, num_worlds: int, resolution: float):
        self.num_worlds = num_worlds
        self.resolution = float(resolution)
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

    def set_world(self, i: int, scene, field: GeodesicField, ray_steps: np.ndarray) -> None:
        """World ``i`` now plays in ``scene`` (a :class:`pipeline.envs.imagenav.env.Scene`) towards ``field``'s
        goal; ``ray_steps`` is the scene's room-label ray sampling (``env.ray_steps``)."""
        apt = scene.apartment
        rows, cols = scene.navigable.shape
        self._grow(rows, cols)
        self.rows[i], self.cols[i] = rows, cols
        self.width[i], self.height[i] = apt.width, apt.height
        for name, grid, fill in (
            ("navigable", scene.navigable, False),
            ("geodesic", field.distance, np.inf),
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
    def _cells(self, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apartment.to_cell / GeodesicField.__call__: truncate, then clip to the world's own grid."""
        r = self.resolution
        rows = np.clip((y / r).astype(np.int64), 0, self.rows[w] - 1)
        cols = np.clip((x / r).astype(np.int64), 0, self.cols[w] - 1)
        return rows, cols

    def geodesic_at(self, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
        rows, cols = self._cells(x, y, w)
        return self.geodesic[w, rows, cols]

    def is_free(self, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
        """ImageNavEnv.is_free: inside the apartment and on a navigable cell."""
        inside = (x >= 0) & (x < self.width[w]) & (y >= 0) & (y < self.height[w])
        rows, cols = self._cells(x, y, w)
        return inside & self.navigable[w, rows, cols]

    def segment_free(self, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, w: np.ndarray):
        """ImageNavEnv.segment_free for flat arrays of segments: points every half cell along each move."""
        dx, dy = x1 - x0, y1 - y0
        half = self.resolution / 2
        ratio = np.hypot(dx, dy) / half
        # The sample count truncates length / half; numpy's and Python's hypot may differ in the last bit, which
        # matters only next to an integer: redo those few with math.hypot, as the single env computes it.
        near = np.flatnonzero(np.abs(ratio - np.round(ratio)) < 1e-6)
        for k in near:
            ratio[k] = math.hypot(dx[k], dy[k]) / half
        counts = np.maximum(2, ratio.astype(np.int64) + 1)
        free = np.empty(len(x0), bool)
        for n in np.unique(counts):
            sel = np.flatnonzero(counts == n)
            t = np.linspace(0.0, 1.0, int(n))[1:]
            px = x0[sel, None] + dx[sel, None] * t
            py = y0[sel, None] + dy[sel, None] * t
            free[sel] = self.is_free(px, py, w[sel, None]).all(axis=1)
        return free

    def oracle_actions(self, pose: np.ndarray, forward_step: float, turn_degrees: float, success: float, stop: float):
        """:func:`pipeline.envs.imagenav.oracle.follower_action` for every world at once: (N,) actions."""
        n = len(pose)
        w = np.arange(n)
        x, y, yaw = pose[:, 0], pose[:, 1], pose[:, 2]
        here = self.geodesic_at(x, y, w)
        turn = math.radians(turn_degrees)
        n_turns = int(round(math.pi / turn))
        ks = np.array(sorted(range(-n_turns + 1, n_turns + 1), key=lambda k: (abs(k), -k)))
        heading = wrap_angle(yaw[:, None] + ks[None, :] * turn)
        nx = x[:, None] + forward_step * np.cos(heading)
        ny = y[:, None] + forward_step * np.sin(heading)
        wk = np.broadcast_to(w[:, None], nx.shape)
        free = self.segment_free(
            np.broadcast_to(x[:, None], nx.shape).ravel(),
            np.broadcast_to(y[:, None], nx.shape).ravel(),
            nx.ravel(),
            ny.ravel(),
            wk.ravel(),
        ).reshape(nx.shape)
        value = self.geodesic_at(nx, ny, wk)
        best_k, best_value = np.zeros(n, np.int64), np.full(n, np.inf)
        for j, k in enumerate(ks):  # the follower's order: ties go to the smallest turn
            better = free[:, j] & (value[:, j] < best_value - 1e-9)
            best_k = np.where(better, k, best_k)
            best_value = np.where(better, value[:, j], best_value)
        move = np.where(best_k == 0, MOVE_FORWARD, np.where(best_k > 0, TURN_LEFT, TURN_RIGHT))
        arrived = (best_value >= here) & (here <= success)
        return np.where((here <= stop) | arrived, STOP, move).astype(np.int64)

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
        rows, cols = self._cells(px, py, ww)
        index = np.arange(len(steps))
        limit = self.ray_samples[w][:, None, None]
        hit = self.walls[ww, rows, cols] & (index < limit)
        first = np.where(hit.any(-1), hit.argmax(-1), limit[..., 0])  # env.ray_rooms: the first wall sample
        ids = self.room_ids[ww, rows, cols]
        seen = (index < first[..., None]) & (ids >= 0)
        last = len(steps) - 1 - seen[..., ::-1].argmax(-1)  # the last room sample before the wall
        looked = np.take_along_axis(ids, last[..., None], -1)[..., 0]
        r0, c0 = self._cells(x, y, w)
        own = self.room_ids[w, r0, c0][:, None]  # Apartment.room_at: no room sample, the agent's own room
        room = np.where(seen.any(-1), looked, own)
        room = np.where(room < 0, room + self.num_rooms[w][:, None], room)  # a doorway's -1 is rooms[-1] there
        return np.take_along_axis(self.room_types[w], room, 1)
