"""Procedural apartments: a seed gives rooms, doorways, furniture, the 2-D grids the agent moves on, and MJCF.

The floor plan is a binary space partition of a rectangle into 3-8 rooms; a random spanning tree of the room
adjacency graph (plus a few extra edges) gets doorways, so every room is reachable. Each room gets a type from
``rooms.ROOM_TYPES``, matched to its size, and is furnished with that type's furniture against its walls, keeping
the space in front of doorways clear. Everything is a pure function of the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import ndimage

from pipeline.config import ConfigError
from pipeline.envs.imagenav import rooms as R
from pipeline.envs.imagenav.cells import to_cells

GENERATOR_VERSION = "apartment-v1"  # bump when a change alters the scenes a seed produces

WALL_THICKNESS = 0.1
DOOR_CLEARANCE = 1.1  # metres in front of a doorway kept free of furniture
DOOR_MARGIN = 0.35  # minimum wall between a doorway and a room corner
DOOR_KEEPOUT_SIDE = 0.15  # metres the floor kept free in front of a doorway reaches past each of its sides


@dataclass(frozen=True)
class LayoutConfig:
    """How apartments are drawn. Defaults give 3-8 rooms of 9-16 m^2, like small real apartments."""

    min_rooms: int = 3
    max_rooms: int = 8
    room_area: tuple[float, float] = (9.0, 16.0)
    min_room_side: float = 2.4
    wall_height: float = 2.6
    door_width: tuple[float, float] = (0.9, 1.1)
    extra_door_prob: float = 0.25
    grid_resolution: float = 0.05

    def __post_init__(self) -> None:
        if not 1 <= self.min_rooms <= self.max_rooms:
            raise ConfigError(
                f"layout.min_rooms={self.min_rooms}, layout.max_rooms={self.max_rooms}: need 1 <= min <= max"
            )
        if self.max_rooms > 16:
            raise ConfigError(f"layout.max_rooms={self.max_rooms} is more than 16; use at most 16 rooms")
        lo, hi = self.room_area
        if not 0 < lo <= hi:
            raise ConfigError(f"layout.room_area={self.room_area} must be (low, high) with 0 < low <= high")
        if self.min_room_side < 1.8:
            raise ConfigError(f"layout.min_room_side={self.min_room_side} m is too small; use at least 1.8")
        if lo < self.min_room_side**2:
            raise ConfigError(
                f"layout.room_area low {lo} m^2 is below min_room_side^2={self.min_room_side**2:.2f}; raise it"
            )
        if not 0 < self.grid_resolution <= 0.1:
            raise ConfigError(f"layout.grid_resolution={self.grid_resolution} must be in (0, 0.1] metres")
        if not 0.6 <= self.door_width[0] <= self.door_width[1] <= 1.6:
            raise ConfigError(f"layout.door_width={self.door_width} must satisfy 0.6 <= low <= high <= 1.6")


@dataclass(frozen=True)
class Room:
    id: int
    type: str
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def type_id(self) -> int:
        return R.ROOM_TYPE_IDS[self.type]

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)


@dataclass(frozen=True)
class Door:
    """A doorway in the wall line ``horizontal`` (y = coord) or vertical (x = coord), centred at ``at``."""

    rooms: tuple[int, int]
    horizontal: bool
    coord: float
    at: float
    width: float


@dataclass(frozen=True)
class Geom:
    """One primitive of the 3-D scene in world coordinates."""

    shape: str
    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    room: int
    kind: str  # "wall", "floor", "ceiling" or the furniture item's name
    material: str | None = None


@dataclass(frozen=True)
class Placed:
    """A placed furniture item: its world footprint (xmin, ymin, xmax, ymax) and room."""

    name: str
    room: int
    footprint: tuple[float, float, float, float]
    obstacle: bool


@dataclass
class Apartment:
    seed: int
    width: float
    height: float
    rooms: list[Room]
    doors: list[Door]
    geoms: list[Geom]
    furniture: list[Placed]
    floors: dict[int, R.FloorStyle]
    config: LayoutConfig = field(default_factory=LayoutConfig)

    # ---- grids (row = y, column = x), computed once per apartment ---------------------------------------
    @property
    def cell_size(self) -> float:
        """Metres per grid cell (``layout.grid_resolution``); ``resolution`` elsewhere is an image's pixels."""
        return self.config.grid_resolution

    @cached_property
    def shape(self) -> tuple[int, int]:
        return (math.ceil(self.height / self.cell_size), math.ceil(self.width / self.cell_size))

    def _cells(self, x0: float, y0: float, x1: float, y1: float) -> tuple[slice, slice]:
        """Grid cells whose centres lie inside the rectangle."""
        r = self.cell_size
        return (
            slice(max(0, math.ceil(y0 / r - 0.5)), max(0, math.floor(y1 / r - 0.5) + 1)),
            slice(max(0, math.ceil(x0 / r - 0.5)), max(0, math.floor(x1 / r - 0.5) + 1)),
        )

    @cached_property
    def room_grid(self) -> np.ndarray:
        """Room id of each cell inside a room's walls; -1 on walls, in doorways and outside."""
        grid = np.full(self.shape, -1, np.int16)
        h = WALL_THICKNESS / 2
        for room in self.rooms:
            grid[self._cells(room.x0 + h, room.y0 + h, room.x1 - h, room.y1 - h)] = room.id
        return grid

    @cached_property
    def wall_grid(self) -> np.ndarray:
        """True where a wall stands (everything that is neither a room interior nor a doorway)."""
        free = self.room_grid >= 0
        for door in self.doors:
            free[self._cells(*_door_rect(door))] = True
        return ~free

    @cached_property
    def obstacle_grid(self) -> np.ndarray:
        grid = self.wall_grid.copy()
        for item in self.furniture:
            if item.obstacle:
                grid[self._cells(*item.footprint)] = True
        return grid

    def navigable_grid(self, agent_radius: float) -> np.ndarray:
        """Cells where the agent's centre may be: free space shrunk by the agent radius."""
        clearance = ndimage.distance_transform_edt(~self.obstacle_grid) * self.cell_size
        return clearance > agent_radius

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        """The grid cell (row, col) of the point (x, y) metres (:func:`.cells.to_cells`)."""
        row, col = to_cells(x, y, self.cell_size, *self.shape)
        return int(row), int(col)

    def to_world(self, row: int | np.ndarray, col: int | np.ndarray) -> tuple:
        r = self.cell_size
        return ((np.asarray(col) + 0.5) * r, (np.asarray(row) + 0.5) * r)

    def room_at(self, x: float, y: float) -> int:
        return int(self.room_grid[self.to_cell(x, y)])


def _door_rect(door: Door) -> tuple[float, float, float, float]:
    h = WALL_THICKNESS / 2 + 1e-3
    a0, a1 = door.at - door.width / 2, door.at + door.width / 2
    if door.horizontal:
        return (a0, door.coord - h, a1, door.coord + h)
    return (door.coord - h, a0, door.coord + h, a1)


# ---- floor plan ---------------------------------------------------------------------------------------------


def _split_rects(rng: np.random.Generator, n: int, cfg: LayoutConfig) -> list[tuple[float, float, float, float]]:
    """Binary space partition of a rectangle sized for ``n`` rooms into ``n`` rooms."""
    area = float(sum(rng.uniform(*cfg.room_area, size=n)))
    aspect = rng.uniform(1.0, 1.6)
    width = max(math.sqrt(area * aspect), cfg.min_room_side)
    height = max(area / width, cfg.min_room_side)
    width, height = (round(width, 2), round(height, 2)) if rng.random() < 0.5 else (round(height, 2), round(width, 2))
    rects = [(0.0, 0.0, width, height)]
    while len(rects) < n:
        order = sorted(range(len(rects)), key=lambda i: -_area(rects[i]))
        for i in order:
            x0, y0, x1, y1 = rects[i]
            w, h = x1 - x0, y1 - y0
            along_x = w > h if abs(w - h) > 0.5 else rng.random() < 0.5
            side = w if along_x else h
            if side < 2 * cfg.min_room_side:
                along_x, side = (not along_x), (h if along_x else w)
                if side < 2 * cfg.min_room_side:
                    continue
            cut = round(rng.uniform(cfg.min_room_side, side - cfg.min_room_side), 2)
            if along_x:
                a, b = (x0, y0, x0 + cut, y1), (x0 + cut, y0, x1, y1)
            else:
                a, b = (x0, y0, x1, y0 + cut), (x0, y0 + cut, x1, y1)
            rects[i : i + 1] = [a, b]
            break
        else:
            break  # nothing left to split: fewer, larger rooms
    return rects


def _area(rect: tuple[float, float, float, float]) -> float:
    return (rect[2] - rect[0]) * (rect[3] - rect[1])


def _shared_walls(rects: list, min_overlap: float) -> list[tuple[int, int, bool, float, float, float]]:
    """Pairs of rooms sharing a wall long enough for a doorway: (a, b, horizontal, coord, lo, hi)."""
    out = []
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            ax0, ay0, ax1, ay1 = rects[a]
            bx0, by0, bx1, by1 = rects[b]
            for coord_a, coord_b, horizontal in (
                (ax1, bx0, False),
                (bx1, ax0, False),
                (ay1, by0, True),
                (by1, ay0, True),
            ):
                if abs(coord_a - coord_b) > 1e-6:
                    continue
                lo, hi = (max(ax0, bx0), min(ax1, bx1)) if horizontal else (max(ay0, by0), min(ay1, by1))
                if hi - lo >= min_overlap:
                    out.append((a, b, horizontal, coord_a, lo, hi))
    return out


def _place_doors(rng: np.random.Generator, rects: list, cfg: LayoutConfig) -> list[Door] | None:
    """Doorways on a random spanning tree of the adjacency graph, plus extras; None if it is disconnected."""
    width = rng.uniform(*cfg.door_width)
    walls = _shared_walls(rects, width + 2 * DOOR_MARGIN)
    order = rng.permutation(len(walls))
    parent = list(range(len(rects)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    doors = []
    for k in order:
        a, b, horizontal, coord, lo, hi = walls[k]
        joined = find(a) != find(b)
        if joined:
            parent[find(a)] = find(b)
        if joined or rng.random() < cfg.extra_door_prob:
            at = rng.uniform(lo + DOOR_MARGIN + width / 2, hi - DOOR_MARGIN - width / 2)
            doors.append(Door((a, b), horizontal, coord, round(float(at), 3), round(float(width), 3)))
    if len({find(i) for i in range(len(rects))}) > 1:
        return None
    return doors


# Typical size rank of each type: big rooms get living/dining/kitchen, small ones bathroom/laundry/hallway.
_SIZE_RANK = {
    "living_room": 6,
    "dining_room": 5,
    "kitchen": 4,
    "bedroom": 3.5,
    "office": 3,
    "hallway": 1.5,
    "laundry": 1,
    "bathroom": 0.5,
}
_ESSENTIAL = ["living_room", "kitchen", "bedroom", "bathroom"]
_EXTRA = ["dining_room", "office", "hallway", "laundry", "bedroom", "bathroom", "office", "dining_room"]


def _assign_types(rng: np.random.Generator, rects: list) -> list[str]:
    """The four rooms every home has first, then a random mix, matched to rooms by size."""
    n = len(rects)
    chosen = (list(rng.permutation(_ESSENTIAL)) + list(rng.permutation(_EXTRA)))[:n]
    chosen.sort(key=lambda t: _SIZE_RANK[t] + rng.uniform(-1.0, 1.0), reverse=True)
    by_area = sorted(range(n), key=lambda i: -_area(rects[i]))
    types = [""] * n
    for room_index, type_name in zip(by_area, chosen, strict=True):
        types[room_index] = str(type_name)
    return types


# ---- walls, floors, furniture ---------------------------------------------------------------------------------


def _side_segments(room: Room, doors: list[Door]) -> dict[str, list[tuple[float, float]]]:
    """For each side of a room, the stretches of wall between its doorways."""
    sides = {
        "south": (True, room.y0, room.x0, room.x1),
        "north": (True, room.y1, room.x0, room.x1),
        "west": (False, room.x0, room.y0, room.y1),
        "east": (False, room.x1, room.y0, room.y1),
    }
    out = {}
    for name, (horizontal, coord, lo, hi) in sides.items():
        gaps = sorted(
            (d.at - d.width / 2, d.at + d.width / 2)
            for d in doors
            if d.horizontal == horizontal and abs(d.coord - coord) < 1e-6 and lo < d.at < hi and room.id in d.rooms
        )
        segments, start = [], lo
        for g0, g1 in gaps:
            segments.append((start, g0))
            start = g1
        segments.append((start, hi))
        out[name] = [(a, b) for a, b in segments if b - a > 1e-3]
    return out


def _wall_geoms(room: Room, doors: list[Door], rgba: tuple, height: float) -> list[Geom]:
    """Each room draws the inner half of its walls in its own colour, so a shared wall has two faces."""
    h = WALL_THICKNESS / 4  # half size of a half-thickness wall
    out = []
    for side, segments in _side_segments(room, doors).items():
        for a, b in segments:
            mid, half = (a + b) / 2, (b - a) / 2
            if side == "south":
                pos, size = (mid, room.y0 + h, height / 2), (half, h, height / 2)
            elif side == "north":
                pos, size = (mid, room.y1 - h, height / 2), (half, h, height / 2)
            elif side == "west":
                pos, size = (room.x0 + h, mid, height / 2), (h, half, height / 2)
            else:
                pos, size = (room.x1 - h, mid, height / 2), (h, half, height / 2)
            out.append(Geom("box", pos, size, rgba, room.id, "wall"))
    return out


def _wall_frame(room: Room, side: str) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Origin on the wall face, direction along the wall (u) and into the room (v) for a side."""
    h = WALL_THICKNESS / 2
    cx, cy = room.centre
    return {
        "south": ((cx, room.y0 + h), (1.0, 0.0), (0.0, 1.0)),
        "north": ((cx, room.y1 - h), (-1.0, 0.0), (0.0, -1.0)),
        "west": ((room.x0 + h, cy), (0.0, -1.0), (1.0, 0.0)),
        "east": ((room.x1 - h, cy), (0.0, 1.0), (-1.0, 0.0)),
    }[side]


def _side_extent(room: Room, side: str) -> tuple[float, float]:
    """Range of the along-wall coordinate u (relative to the room centre) usable on that side."""
    h = WALL_THICKNESS / 2
    half = (room.x1 - room.x0) / 2 - h if side in ("south", "north") else (room.y1 - room.y0) / 2 - h
    return (-half, half)


def _transform(item: R.Item, origin, du, dv, offset_u: float) -> tuple[list[Geom], tuple]:
    """Item parts from the local wall frame to world geoms, plus the world footprint."""
    geoms = []
    for part in item.parts:
        u, v, z = part.pos
        u += offset_u
        x = origin[0] + u * du[0] + v * dv[0]
        y = origin[1] + u * du[1] + v * dv[1]
        if part.shape == "box":
            along_x = abs(du[0]) > 0.5
            hx, hy = (part.size[0], part.size[1]) if along_x else (part.size[1], part.size[0])
            size = (hx, hy, part.size[2])
        else:
            size = part.size
        geoms.append(Geom(part.shape, (x, y, z), size, part.rgba, -1, item.name))
    c0 = (origin[0] + (offset_u - item.width / 2) * du[0], origin[1] + (offset_u - item.width / 2) * du[1])
    c1 = (
        origin[0] + (offset_u + item.width / 2) * du[0] + item.depth * dv[0],
        origin[1] + (offset_u + item.width / 2) * du[1] + item.depth * dv[1],
    )
    footprint = (min(c0[0], c1[0]), min(c0[1], c1[1]), max(c0[0], c1[0]), max(c0[1], c1[1]))
    return geoms, footprint


def _overlaps(a: tuple, b: tuple, margin: float = 0.0) -> bool:
    return a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin


def _keepouts(room: Room, doors: list[Door]) -> list[tuple[float, float, float, float]]:
    """The floor in front of each of the room's doorways, on the room's side."""
    out = []
    for d in doors:
        if room.id not in d.rooms:
            continue
        a0, a1 = d.at - d.width / 2 - DOOR_KEEPOUT_SIDE, d.at + d.width / 2 + DOOR_KEEPOUT_SIDE
        if d.horizontal:
            into = 1.0 if abs(d.coord - room.y0) < 1e-6 else -1.0
            y_far = d.coord + into * DOOR_CLEARANCE
            out.append((a0, min(d.coord, y_far), a1, max(d.coord, y_far)))
        else:
            into = 1.0 if abs(d.coord - room.x0) < 1e-6 else -1.0
            x_far = d.coord + into * DOOR_CLEARANCE
            out.append((min(d.coord, x_far), a0, max(d.coord, x_far), a1))
    return out


def _is_exterior(room: Room, side: str, width: float, height: float) -> bool:
    return {
        "south": room.y0 < 1e-6,
        "north": abs(room.y1 - height) < 1e-6,
        "west": room.x0 < 1e-6,
        "east": abs(room.x1 - width) < 1e-6,
    }[side]


# Furnishing (``_Furnisher``): how hard to try, and the gaps furniture keeps.
REQUIRED_ITEM_TRIES = 5  # a type's signature piece is rebuilt (a new size) up to this many times until one fits
WALL_SPOT_TRIES = 40  # random spots along the walls tried for one wall item
CENTRE_SPOT_TRIES = 20  # random spots around the room centre tried for one centre item
WALL_END_GAP = 0.05  # metres kept between a wall item and the ends of its wall
TALL_ITEM_HEIGHT = 1.2  # an item whose top is above this also takes its stretch of wall at eye level
WALL_ITEM_FLOOR_GAP = 0.05  # metres kept between the footprints of two floor items against walls
CENTRE_JITTER = 0.3  # a centre item's spot: the room centre +- this fraction of the room's half extents
CENTRE_WALL_MARGIN = 0.6  # metres kept between a centre item's footprint and the room's walls
CENTRE_FLOOR_GAP = 0.3  # metres kept between a centre obstacle and the other floor items


def _item_top(item: R.Item) -> float:
    """Height of an item's highest point (a box's size is its half extents; the other shapes' size[1] is the half
    height)."""
    return max(p.pos[2] + p.size[2 if p.shape == "box" else 1] for p in item.parts)


@dataclass
class _Furnisher:
    """Places one room's furniture, keeping what is already placed: floor footprints and used stretches of wall.

    Every random draw comes from ``rng`` in a fixed order, so a room's furniture is a pure function of the seed.
    """

    rng: np.random.Generator
    room: Room
    keepouts: list[tuple[float, float, float, float]]  # the floor in front of doorways
    segments: dict[str, list[tuple[float, float]]]  # per side, the stretches of solid wall (no doorway)
    exterior: dict[str, bool]  # per side, whether it is an outer wall of the apartment (windows go there only)
    floor_items: list[tuple] = field(default_factory=list)  # footprints already on the floor
    wall_items: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # u-intervals used at eye level
    geoms: list[Geom] = field(default_factory=list)
    placed: list[Placed] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.wall_items = {side: [] for side in self.segments}

    def _on_solid_wall(self, side: str, origin, du, u: float, item: R.Item) -> bool:
        """Whether the item's stretch of wall, centred at ``u`` along the side, crosses no doorway."""
        centre_along = origin[0] * abs(du[0]) + origin[1] * abs(du[1])
        sign = du[0] + du[1]
        a, b = sorted((centre_along + sign * (u - item.width / 2), centre_along + sign * (u + item.width / 2)))
        return any(s0 <= a and b <= s1 for s0, s1 in self.segments[side])

    def _wall_taken(self, side: str, u: float, item: R.Item) -> bool:
        return any(u - item.width / 2 < e1 and e0 < u + item.width / 2 for e0, e1 in self.wall_items[side])

    def _floor_blocked(self, footprint: tuple, gap: float) -> bool:
        """Whether a footprint is in front of a doorway or within ``gap`` of a floor item already placed."""
        return any(_overlaps(footprint, k) for k in self.keepouts) or any(
            _overlaps(footprint, f, gap) for f in self.floor_items
        )

    def try_wall(self, item: R.Item) -> bool:
        """Put ``item`` against a wall at one of ``WALL_SPOT_TRIES`` random spots; False if none fits."""
        sides = list(self.segments)
        for _ in range(WALL_SPOT_TRIES):
            side = sides[int(self.rng.integers(len(sides)))]
            if item.name == "window" and not self.exterior[side]:
                continue
            lo, hi = _side_extent(self.room, side)
            if hi - lo < item.width + 2 * WALL_END_GAP:
                continue
            u = float(self.rng.uniform(lo + item.width / 2 + WALL_END_GAP, hi - item.width / 2 - WALL_END_GAP))
            origin, du, dv = _wall_frame(self.room, side)
            if not self._on_solid_wall(side, origin, du, u, item):
                continue
            item_geoms, footprint = _transform(item, origin, du, dv, u)
            takes_wall = item.on_wall or _item_top(item) > TALL_ITEM_HEIGHT
            if takes_wall and self._wall_taken(side, u, item):
                continue
            if not item.on_wall:
                if self._floor_blocked(footprint, WALL_ITEM_FLOOR_GAP):
                    continue
                self.floor_items.append(footprint)
            if takes_wall:
                self.wall_items[side].append((u - item.width / 2, u + item.width / 2))
            self._accept(item, item_geoms, footprint)
            return True
        return False

    def try_centre(self, item: R.Item) -> bool:
        """Put ``item`` near the room's centre at one of ``CENTRE_SPOT_TRIES`` random spots; False if none fits."""
        room = self.room
        cx, cy = room.centre
        for _ in range(CENTRE_SPOT_TRIES):
            x = cx + self.rng.uniform(-CENTRE_JITTER, CENTRE_JITTER) * (room.x1 - room.x0) / 2
            y = cy + self.rng.uniform(-CENTRE_JITTER, CENTRE_JITTER) * (room.y1 - room.y0) / 2
            item_geoms, _ = _transform(item, (x, y), (1.0, 0.0), (0.0, 1.0), 0.0)
            # Centre items are built around v = 0, so the footprint is centred on (x, y).
            footprint = (x - item.width / 2, y - item.depth / 2, x + item.width / 2, y + item.depth / 2)
            inside = (
                footprint[0] > room.x0 + CENTRE_WALL_MARGIN
                and footprint[2] < room.x1 - CENTRE_WALL_MARGIN
                and footprint[1] > room.y0 + CENTRE_WALL_MARGIN
                and footprint[3] < room.y1 - CENTRE_WALL_MARGIN
            )
            if not inside:
                continue
            if item.obstacle:
                if self._floor_blocked(footprint, CENTRE_FLOOR_GAP):
                    continue
                self.floor_items.append(footprint)
            self._accept(item, item_geoms, footprint)
            return True
        return False

    def _accept(self, item: R.Item, item_geoms: list[Geom], footprint: tuple) -> None:
        self.geoms.extend(Geom(g.shape, g.pos, g.size, g.rgba, self.room.id, g.kind) for g in item_geoms)
        self.placed.append(Placed(item.name, self.room.id, footprint, item.obstacle))


def _furnish(
    rng: np.random.Generator, room: Room, doors: list[Door], width: float, height: float
) -> tuple[list[Geom], list[Placed]]:
    """Required furniture of the type first, then a few optional pieces, then centre pieces."""
    style = R.STYLES[room.type]
    segments = _side_segments(room, doors)
    exterior = {side: _is_exterior(room, side, width, height) for side in segments}
    furnisher = _Furnisher(rng, room, _keepouts(room, doors), segments, exterior)
    n_optional = int(rng.integers(1, len(style.optional) + 1))
    optional = [style.optional[i] for i in rng.permutation(len(style.optional))[:n_optional]]
    for builder in style.required:  # a type's signature pieces get several sizes and many spots to fit
        for _ in range(REQUIRED_ITEM_TRIES):
            if furnisher.try_wall(builder(rng)):
                break
    for builder in optional:
        furnisher.try_wall(builder(rng))
    for builder in style.centre:
        furnisher.try_centre(builder(rng))
    return furnisher.geoms, furnisher.placed


def generate_apartment(seed: int, config: LayoutConfig | None = None) -> Apartment:
    """The apartment of a seed: same seed and config, same apartment, on every machine."""
    cfg = config or LayoutConfig()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x41A7]))
    for _ in range(100):
        n = int(rng.integers(cfg.min_rooms, cfg.max_rooms + 1))
        rects = _split_rects(rng, n, cfg)
        doors = _place_doors(rng, rects, cfg)
        if doors is not None:
            break
    else:  # pragma: no cover - needs a pathological config
        raise ConfigError(f"could not build a connected apartment for seed {seed}; relax layout.min_room_side")
    width = max(r[2] for r in rects)
    height = max(r[3] for r in rects)
    types = _assign_types(rng, rects)
    room_list = [Room(i, types[i], *rects[i]) for i in range(len(rects))]

    geoms: list[Geom] = []
    furniture: list[Placed] = []
    floors: dict[int, R.FloorStyle] = {}
    for room in room_list:
        style = R.STYLES[room.type]
        floor = style.floors[int(rng.integers(len(style.floors)))]
        floors[room.id] = R.FloorStyle(
            floor.builtin, R._jitter(rng, floor.rgb1, 0.04), R._jitter(rng, floor.rgb2, 0.04), floor.repeat,
            floor.mark, floor.random,
        )  # fmt: skip
        cx, cy = room.centre
        half = ((room.x1 - room.x0) / 2, (room.y1 - room.y0) / 2, 0.01)
        geoms.append(Geom("box", (cx, cy, -0.01), half, (1, 1, 1, 1), room.id, "floor", f"floor{room.id}"))
        wall_rgba = (*R._jitter(rng, style.walls[int(rng.integers(len(style.walls)))], 0.04), 1.0)
        geoms.extend(_wall_geoms(room, doors, wall_rgba, cfg.wall_height))
        room_geoms, room_items = _furnish(rng, room, doors, width, height)
        geoms.extend(room_geoms)
        furniture.extend(room_items)
    ceiling = (width / 2, height / 2, cfg.wall_height + 0.01)
    geoms.append(Geom("box", ceiling, (width / 2, height / 2, 0.01), (0.95, 0.95, 0.93, 1), -1, "ceiling"))
    return Apartment(seed, width, height, room_list, doors, geoms, furniture, floors, cfg)


# ---- MJCF -------------------------------------------------------------------------------------------------------


VIEW_FOV_DEGREES = 90.0  # each of the 4 panorama cameras: 4 x 90 = the full circle


def _fmt(values) -> str:
    return " ".join(f"{v:.4g}" for v in values)


def apartment_mjcf(apt: Apartment, eye_height: float, resolution: int, visual_xml: str = "") -> str:
    """MJCF of the apartment with a mocap ``agent`` body carrying 4 cameras at 0/90/180/270 degrees.

    The cameras look counter-clockwise from the agent heading: view k looks at heading + k * 90 degrees. Each has
    a 90-degree field of view (``fovy``; its images are square, so horizontally too), so the 4 views tile the
    circle: the right edge of view k + 1 is the left edge of view k. ``<global fovy>`` would set only the free
    camera. All geoms have collisions off: the agent moves on the 2-D grid, MuJoCo only draws.
    """
    assets = []
    for room_id, floor in apt.floors.items():
        colours = f'rgb1="{_fmt(floor.rgb1)}"'
        if floor.builtin == "checker":
            colours += f' rgb2="{_fmt(floor.rgb2)}"'
        if floor.mark == "random":
            colours += f' mark="random" random="{floor.random}" markrgb="{_fmt(floor.rgb2)}"'
        # A checker texture holds 2x2 tiles; texrepeat counts texture repeats per metre (texuniform).
        repeat = (floor.repeat[0] / 2, floor.repeat[1] / 2) if floor.builtin == "checker" else floor.repeat
        assets.append(
            f'<texture name="floor{room_id}" type="2d" builtin="{floor.builtin}" {colours} width="128" height="128"/>'
            f'<material name="floor{room_id}" texture="floor{room_id}" texrepeat="{_fmt(repeat)}" texuniform="true" '
            'specular="0.05" shininess="0.1"/>'
        )
    body = []
    for g in apt.geoms:
        size = g.size if g.shape == "box" else g.size[:2]
        material = f' material="{g.material}"' if g.material else ""
        body.append(f'<geom type="{g.shape}" pos="{_fmt(g.pos)}" size="{_fmt(size)}" rgba="{_fmt(g.rgba)}"{material}/>')
    cameras = []
    for k in range(4):
        phi = k * math.pi / 2
        # MuJoCo cameras look along their -z axis with +y up: x axis = (sin phi, -cos phi, 0), y axis = +z.
        axes = _fmt((math.sin(phi), -math.cos(phi), 0, 0, 0, 1))
        cameras.append(f'<camera name="view{k}" xyaxes="{axes}" fovy="{VIEW_FOV_DEGREES:g}"/>')
    extent = max(apt.width, apt.height)
    return f"""<mujoco model="apartment_{apt.seed}">
  <statistic extent="{extent:.3f}" center="{apt.width / 2:.3f} {apt.height / 2:.3f} 1"/>
  <visual>
    <global offwidth="{4 * resolution}" offheight="{resolution}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="{0.05 / extent:.5f}" zfar="{3.0:.1f}"/>
    {visual_xml}
  </visual>
  <default><geom contype="0" conaffinity="0" material="matte"/></default>
  <asset><material name="matte" specular="0.1" shininess="0.1"/>{"".join(assets)}</asset>
  <worldbody>
    <light directional="true" pos="0 0 5" dir="0.3 0.2 -1" diffuse="0.2 0.2 0.2" specular="0 0 0" castshadow="false"/>
    {"".join(body)}
    <body name="agent" mocap="true" pos="{apt.width / 2:.3f} {apt.height / 2:.3f} {eye_height:.3f}">
      {"".join(cameras)}
    </body>
  </worldbody>
</mujoco>"""
