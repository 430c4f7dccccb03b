"""Room types: the vocabulary, their floor and wall materials, and their furniture built from primitives.

A room type must be recognisable the way a real room is, by what stands in it (a stove and counters, a bed and a
nightstand, a toilet and a bathtub) and by its typical materials, with enough variation within a type (colours,
sizes, placement) that the type is learnable but not a single-colour lookup. Furniture is described in a local
frame against a wall: ``u`` runs along the wall (centred on 0), ``v`` points from the wall into the room, ``z`` up.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

ROOM_TYPES: tuple[str, ...] = (
    "kitchen",
    "bedroom",
    "bathroom",
    "living_room",
    "dining_room",
    "office",
    "hallway",
    "laundry",
)
ROOM_TYPE_IDS = {name: i for i, name in enumerate(ROOM_TYPES)}

# Colours for top-down maps and legends (not used in the 3-D scene).
MAP_COLOURS: dict[str, tuple[float, float, float]] = {
    "kitchen": (0.95, 0.75, 0.35),
    "bedroom": (0.55, 0.65, 0.95),
    "bathroom": (0.45, 0.85, 0.85),
    "living_room": (0.65, 0.90, 0.50),
    "dining_room": (0.95, 0.55, 0.55),
    "office": (0.75, 0.60, 0.90),
    "hallway": (0.80, 0.80, 0.80),
    "laundry": (0.90, 0.85, 0.60),
}


@dataclass(frozen=True)
class Part:
    """One primitive of a piece of furniture, in the item's local wall frame (metres)."""

    shape: str  # "box" or "cylinder"
    pos: tuple[float, float, float]  # centre (u, v, z)
    size: tuple[float, float, float]  # box half sizes (u, v, z); cylinder (radius, half height, unused)
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Item:
    """A piece of furniture: its parts, footprint and whether the agent collides with it."""

    name: str
    parts: tuple[Part, ...]
    width: float  # footprint along the wall
    depth: float  # footprint away from the wall
    obstacle: bool = True
    on_wall: bool = False  # hangs on the wall (painting, mirror): no footprint


@dataclass(frozen=True)
class FloorStyle:
    """A MuJoCo builtin texture for a floor: checker tiles, planks or noisy carpet/concrete."""

    builtin: str  # "checker" or "flat"
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    repeat: tuple[float, float]  # texture repeats per metre (texuniform)
    mark: str = "none"  # "random": speckles of colour rgb2 on rgb1, for carpet and concrete
    random: float = 0.0


Rng = np.random.Generator


def _jitter(rng: Rng, rgb: tuple[float, float, float], amount: float = 0.06) -> tuple[float, float, float]:
    return tuple(float(np.clip(c + rng.uniform(-amount, amount), 0.0, 1.0)) for c in rgb)  # type: ignore[return-value]


def _pick(rng: Rng, options: list[tuple[float, float, float]], amount: float = 0.05) -> tuple[float, ...]:
    return (*_jitter(rng, options[int(rng.integers(len(options)))], amount), 1.0)


WOODS = [(0.55, 0.38, 0.22), (0.70, 0.52, 0.32), (0.40, 0.26, 0.15), (0.78, 0.64, 0.45)]
WHITES = [(0.93, 0.93, 0.92), (0.88, 0.89, 0.90), (0.96, 0.94, 0.88)]
FABRICS = [(0.35, 0.45, 0.65), (0.60, 0.30, 0.30), (0.40, 0.55, 0.40), (0.55, 0.50, 0.45), (0.30, 0.30, 0.35)]
BEDDING = [(0.85, 0.75, 0.80), (0.60, 0.70, 0.85), (0.90, 0.85, 0.70), (0.70, 0.80, 0.70), (0.80, 0.55, 0.45)]
STEELS = [(0.72, 0.74, 0.76), (0.60, 0.62, 0.65)]
BLACK = (0.06, 0.06, 0.07, 1.0)


def _box(u: float, v: float, z: float, hu: float, hv: float, hz: float, rgba: tuple[float, ...]) -> Part:
    return Part("box", (u, v, z), (hu, hv, hz), tuple(rgba))  # type: ignore[arg-type]


def _cyl(u: float, v: float, z: float, r: float, hz: float, rgba: tuple[float, ...]) -> Part:
    return Part("cylinder", (u, v, z), (r, hz, 0.0), tuple(rgba))  # type: ignore[arg-type]


# ---- furniture builders: each returns an Item in the local wall frame --------------------------------------


def bed(rng: Rng) -> Item:
    w, d = rng.uniform(1.0, 1.8), rng.uniform(1.9, 2.1)
    wood, linen, blanket = _pick(rng, WOODS), _pick(rng, WHITES), _pick(rng, BEDDING, 0.1)
    parts = (
        _box(0, d / 2, 0.15, w / 2, d / 2, 0.15, wood),
        _box(0, d / 2 + 0.15, 0.42, w / 2 - 0.03, d / 2 - 0.15, 0.12, blanket),
        _box(0, 0.25, 0.40, w / 2 - 0.08, 0.15, 0.10, linen),  # pillows at the head
        _box(0, 0.04, 0.55, w / 2, 0.04, 0.55, wood),  # headboard against the wall
    )
    return Item("bed", parts, w, d)


def nightstand(rng: Rng) -> Item:
    wood = _pick(rng, WOODS)
    lamp = _pick(rng, [(0.95, 0.90, 0.70), (0.90, 0.90, 0.95)])
    parts = (_box(0, 0.2, 0.28, 0.22, 0.2, 0.28, wood), _cyl(0, 0.2, 0.72, 0.09, 0.16, lamp))
    return Item("nightstand", parts, 0.45, 0.4)


def wardrobe(rng: Rng) -> Item:
    w = rng.uniform(1.0, 1.8)
    colour = _pick(rng, WOODS + WHITES)
    return Item("wardrobe", (_box(0, 0.3, 1.0, w / 2, 0.3, 1.0, colour),), w, 0.6)


def sofa(rng: Rng) -> Item:
    w = rng.uniform(1.8, 2.6)
    fabric = _pick(rng, FABRICS, 0.08)
    parts = (
        _box(0, 0.45, 0.22, w / 2, 0.45, 0.22, fabric),
        _box(0, 0.1, 0.55, w / 2, 0.1, 0.3, fabric),  # back rest
        _box(-w / 2 + 0.1, 0.45, 0.35, 0.1, 0.45, 0.35, fabric),
        _box(w / 2 - 0.1, 0.45, 0.35, 0.1, 0.45, 0.35, fabric),
    )
    return Item("sofa", parts, w, 0.9)


def tv_stand(rng: Rng) -> Item:
    w = rng.uniform(1.2, 1.8)
    wood = _pick(rng, WOODS + [(0.15, 0.15, 0.15)])
    screen_w = min(w - 0.1, rng.uniform(0.9, 1.4))
    parts = (
        _box(0, 0.22, 0.25, w / 2, 0.22, 0.25, wood),
        _box(0, 0.12, 0.95, screen_w / 2, 0.03, 0.35, BLACK),
    )
    return Item("tv", parts, w, 0.45)


def bookshelf(rng: Rng) -> Item:
    w = rng.uniform(0.8, 1.4)
    wood = _pick(rng, WOODS + WHITES)
    parts = [_box(0, 0.17, 0.95, w / 2, 0.17, 0.95, wood)]
    for z in (0.45, 0.95, 1.45):  # a row of coloured book spines on each shelf
        books = _pick(rng, [(0.7, 0.2, 0.2), (0.2, 0.3, 0.6), (0.8, 0.7, 0.3), (0.3, 0.5, 0.3)], 0.15)
        parts.append(_box(0, 0.34, z, w / 2 - 0.05, 0.01, 0.15, books))
    return Item("bookshelf", tuple(parts), w, 0.35)


def counter_run(rng: Rng) -> Item:
    w = rng.uniform(1.8, 3.2)
    cabinet, top = (
        _pick(rng, WHITES + WOODS),
        _pick(rng, [(0.2, 0.2, 0.22), (0.85, 0.85, 0.82), (0.5, 0.45, 0.4)]),
    )
    parts = (
        _box(0, 0.3, 0.43, w / 2, 0.3, 0.43, cabinet),
        _box(0, 0.31, 0.89, w / 2, 0.31, 0.03, top),
        _box(0, 0.18, 1.85, w / 2, 0.18, 0.35, cabinet),  # upper cabinets
        _box(0, 0.01, 1.2, w / 2, 0.01, 0.28, _pick(rng, WHITES + [(0.6, 0.75, 0.8)], 0.1)),  # backsplash tiles
    )
    return Item("counters", parts, w, 0.62)


def stove(rng: Rng) -> Item:
    steel = _pick(rng, STEELS + WHITES)
    parts = (
        _box(0, 0.3, 0.45, 0.3, 0.3, 0.45, steel),
        _box(0, 0.3, 0.91, 0.3, 0.3, 0.01, BLACK),
        _cyl(-0.13, 0.2, 0.93, 0.08, 0.01, (0.5, 0.1, 0.05, 1.0)),  # burners
        _cyl(0.13, 0.4, 0.93, 0.08, 0.01, (0.5, 0.1, 0.05, 1.0)),
        _box(0, 0.05, 1.6, 0.3, 0.05, 0.08, steel),  # hood
    )
    return Item("stove", parts, 0.6, 0.6)


def fridge(rng: Rng) -> Item:
    colour = _pick(rng, STEELS + WHITES)
    parts = (_box(0, 0.35, 0.9, 0.35, 0.35, 0.9, colour), _box(0.25, 0.71, 1.1, 0.02, 0.01, 0.3, BLACK))
    return Item("fridge", parts, 0.7, 0.72)


def toilet(rng: Rng) -> Item:
    white = _pick(rng, WHITES, 0.02)
    parts = (
        _box(0, 0.1, 0.55, 0.2, 0.1, 0.2, white),  # tank
        _cyl(0, 0.42, 0.2, 0.19, 0.2, white),  # bowl
        _cyl(0, 0.42, 0.41, 0.2, 0.015, _pick(rng, WHITES + [(0.2, 0.2, 0.2)])),  # seat
    )
    return Item("toilet", parts, 0.45, 0.65)


def bathtub(rng: Rng) -> Item:
    white = _pick(rng, WHITES, 0.02)
    w = rng.uniform(1.5, 1.8)
    water = (0.55, 0.75, 0.9, 1.0)
    parts = (
        _box(0, 0.37, 0.27, w / 2, 0.37, 0.27, white),
        _box(0, 0.37, 0.55, w / 2 - 0.08, 0.3, 0.01, water),
    )
    return Item("bathtub", parts, w, 0.75)


def sink(rng: Rng) -> Item:
    white = _pick(rng, WHITES, 0.02)
    parts = (
        _cyl(0, 0.25, 0.4, 0.08, 0.4, white),
        _box(0, 0.25, 0.84, 0.3, 0.24, 0.06, white),
        _box(0, 0.01, 1.5, 0.3, 0.01, 0.35, (0.80, 0.86, 0.90, 1.0)),  # mirror
    )
    return Item("sink", parts, 0.6, 0.5)


def desk(rng: Rng) -> Item:
    w = rng.uniform(1.1, 1.6)
    wood = _pick(rng, WOODS + WHITES)
    parts = (
        _box(0, 0.35, 0.74, w / 2, 0.35, 0.02, wood),
        _box(-w / 2 + 0.02, 0.35, 0.36, 0.02, 0.35, 0.36, wood),
        _box(w / 2 - 0.02, 0.35, 0.36, 0.02, 0.35, 0.36, wood),
        _box(0, 0.15, 1.02, 0.28, 0.02, 0.18, BLACK),  # monitor
        _cyl(0, 0.95, 0.45, 0.25, 0.05, _pick(rng, FABRICS)),  # chair seat in front of the desk
        _box(0, 1.18, 0.75, 0.22, 0.03, 0.25, _pick(rng, FABRICS)),
    )
    return Item("desk", parts, w, 1.25)


def filing_cabinet(rng: Rng) -> Item:
    colour = _pick(rng, STEELS + [(0.25, 0.3, 0.35)])
    return Item("filing_cabinet", (_box(0, 0.25, 0.5, 0.22, 0.25, 0.5, colour),), 0.45, 0.5)


def washer(rng: Rng) -> Item:
    white = _pick(rng, WHITES, 0.02)
    parts = (
        _box(0, 0.3, 0.43, 0.3, 0.3, 0.43, white),
        _box(0, 0.61, 0.5, 0.18, 0.01, 0.18, (0.15, 0.2, 0.25, 1)),
    )
    return Item("washer", parts, 0.6, 0.62)


def laundry_shelf(rng: Rng) -> Item:
    w = rng.uniform(0.8, 1.4)
    steel = _pick(rng, STEELS)
    parts = [_box(0, 0.2, 0.9, w / 2, 0.2, 0.02, steel), _box(0, 0.2, 1.5, w / 2, 0.2, 0.02, steel)]
    for z in (0.99, 1.59):  # detergent bottles
        parts.append(_box(0, 0.2, z, w / 2 - 0.1, 0.1, 0.08, _pick(rng, [(0.1, 0.4, 0.9), (0.9, 0.5, 0.1)], 0.1)))
    parts.append(_cyl(0, 0.25, 0.3, 0.22, 0.3, _pick(rng, [(0.85, 0.85, 0.8), (0.4, 0.6, 0.8)])))  # basket
    return Item("laundry_shelf", tuple(parts), w, 0.45)


def shoe_cabinet(rng: Rng) -> Item:
    w = rng.uniform(0.8, 1.4)
    colour = _pick(rng, WOODS + WHITES)
    parts = (_box(0, 0.17, 0.45, w / 2, 0.17, 0.45, colour), _cyl(w / 2 + 0.15, 0.2, 0.9, 0.03, 0.9, BLACK))
    return Item("shoe_cabinet", parts, w + 0.3, 0.35)


def sideboard(rng: Rng) -> Item:
    w = rng.uniform(1.2, 2.0)
    parts = (
        _box(0, 0.22, 0.42, w / 2, 0.22, 0.42, _pick(rng, WOODS)),
        _cyl(w / 4, 0.22, 0.97, 0.1, 0.13, _pick(rng, [(0.9, 0.9, 0.95), (0.3, 0.5, 0.7)])),  # vase
    )
    return Item("sideboard", parts, w, 0.45)


def armchair(rng: Rng) -> Item:
    fabric = _pick(rng, FABRICS, 0.1)
    parts = (_box(0, 0.4, 0.22, 0.4, 0.4, 0.22, fabric), _box(0, 0.1, 0.55, 0.4, 0.1, 0.33, fabric))
    return Item("armchair", parts, 0.8, 0.8)


def plant(rng: Rng) -> Item:
    parts = (
        _cyl(0, 0.25, 0.2, 0.17, 0.2, _pick(rng, [(0.7, 0.4, 0.25), (0.9, 0.9, 0.9), (0.2, 0.2, 0.2)])),
        _cyl(0, 0.25, 0.75, 0.25, 0.35, _pick(rng, [(0.2, 0.5, 0.2), (0.25, 0.45, 0.15)], 0.06)),
    )
    return Item("plant", parts, 0.5, 0.5)


def painting(rng: Rng) -> Item:
    """A landmark on a wall: a frame and two colour fields, different in every painting."""
    w, h = rng.uniform(0.5, 1.2), rng.uniform(0.4, 0.8)
    c1, c2 = (*rng.uniform(0, 1, 3), 1.0), (*rng.uniform(0, 1, 3), 1.0)
    parts = (
        _box(0, 0.015, 1.6, w / 2, 0.015, h / 2, _pick(rng, WOODS + [(0.1, 0.1, 0.1)])),
        _box(-w / 4, 0.035, 1.6, w / 4 - 0.03, 0.005, h / 2 - 0.04, c1),
        _box(w / 4, 0.035, 1.6, w / 4 - 0.03, 0.005, h / 2 - 0.04, c2),
    )
    return Item("painting", parts, w, 0.04, obstacle=False, on_wall=True)


def window(rng: Rng) -> Item:
    w = rng.uniform(0.9, 1.6)
    parts = (_box(0, 0.01, 1.45, w / 2, 0.012, 0.6, (0.70, 0.85, 0.97, 1.0)),)
    return Item("window", parts, w, 0.03, obstacle=False, on_wall=True)


# Centre pieces, in a frame centred on the room: u along x, v along y.
def dining_set(rng: Rng) -> Item:
    w, d = rng.uniform(1.2, 1.8), rng.uniform(0.8, 1.0)
    wood, chair = _pick(rng, WOODS), _pick(rng, WOODS + FABRICS)
    parts = [_box(0, 0, 0.74, w / 2, d / 2, 0.03, wood), _cyl(0, 0, 0.36, 0.08, 0.36, wood)]
    for su in (-1, 1):  # two chairs on each long side: seat and back rest
        for sv in (-1, 1):
            cu, cv = su * w / 4, sv * (d / 2 + 0.3)
            parts.append(_box(cu, cv, 0.45, 0.2, 0.2, 0.03, chair))
            parts.append(_box(cu, cv + sv * 0.18, 0.75, 0.2, 0.02, 0.28, chair))
    return Item("dining_table", tuple(parts), w + 0.2, d + 1.0)


def rug(rng: Rng) -> Item:
    w, d = rng.uniform(1.4, 2.4), rng.uniform(1.0, 1.8)
    colour = _pick(rng, [(0.6, 0.2, 0.2), (0.2, 0.3, 0.5), (0.8, 0.75, 0.6), (0.3, 0.4, 0.3)], 0.1)
    return Item("rug", (_box(0, 0, 0.004, w / 2, d / 2, 0.004, colour),), w, d, obstacle=False)


def coffee_table(rng: Rng) -> Item:
    parts = (_box(0, 0, 0.22, 0.5, 0.3, 0.22, _pick(rng, WOODS + [(0.15, 0.15, 0.15)])),)
    return Item("coffee_table", parts, 1.0, 0.6)


Builder = Callable[[Rng], Item]


@dataclass(frozen=True)
class RoomStyle:
    """What makes a type: floor and wall palettes, furniture it must have, and furniture it may have."""

    floors: tuple[FloorStyle, ...]
    walls: tuple[tuple[float, float, float], ...]
    required: tuple[Builder, ...]
    optional: tuple[Builder, ...]
    centre: tuple[Builder, ...] = ()
    min_area: float = 6.0


def _tiles(a: tuple, b: tuple, size: float) -> FloorStyle:
    return FloorStyle("checker", a, b, (1 / size, 1 / size))


def _planks(a: tuple, b: tuple) -> FloorStyle:
    return FloorStyle("checker", a, b, (0.6, 3.0))


def _carpet(a: tuple, speckle: float = 0.25) -> FloorStyle:
    dark = tuple(c * 0.75 for c in a)  # speckles a shade darker than the pile
    return FloorStyle("flat", a, dark, (1.0, 1.0), mark="random", random=speckle)  # type: ignore[arg-type]


STYLES: dict[str, RoomStyle] = {
    "kitchen": RoomStyle(
        floors=(
            _tiles((0.9, 0.9, 0.88), (0.35, 0.35, 0.38), 0.35),
            _tiles((0.85, 0.8, 0.7), (0.7, 0.6, 0.5), 0.45),
        ),
        walls=((0.95, 0.93, 0.85), (0.85, 0.92, 0.85), (0.98, 0.98, 0.98)),
        required=(counter_run, stove, fridge),
        optional=(window, painting, plant),
    ),
    "bedroom": RoomStyle(
        floors=(
            _carpet((0.80, 0.72, 0.62)),
            _carpet((0.60, 0.58, 0.72)),
            _planks((0.72, 0.55, 0.38), (0.66, 0.5, 0.34)),
        ),
        walls=((0.80, 0.82, 0.95), (0.95, 0.85, 0.85), (0.90, 0.88, 0.80)),
        required=(bed, nightstand, wardrobe),
        optional=(painting, window, nightstand, plant),
    ),
    "bathroom": RoomStyle(
        floors=(
            _tiles((0.95, 0.95, 0.95), (0.3, 0.5, 0.7), 0.15),
            _tiles((0.9, 0.95, 0.92), (0.5, 0.75, 0.7), 0.12),
        ),
        walls=((0.75, 0.88, 0.95), (0.92, 0.96, 0.96), (0.80, 0.92, 0.85)),
        required=(toilet, bathtub, sink),
        optional=(plant,),
        min_area=4.0,
    ),
    "living_room": RoomStyle(
        floors=(
            _planks((0.62, 0.45, 0.28), (0.56, 0.40, 0.25)),
            _planks((0.78, 0.66, 0.5), (0.72, 0.6, 0.45)),
        ),
        walls=((0.95, 0.92, 0.82), (0.85, 0.85, 0.80), (0.78, 0.85, 0.78)),
        required=(sofa, tv_stand),
        optional=(bookshelf, armchair, plant, painting, window),
        centre=(coffee_table, rug),
    ),
    "dining_room": RoomStyle(
        floors=(
            _planks((0.45, 0.3, 0.2), (0.4, 0.27, 0.17)),
            _tiles((0.8, 0.72, 0.62), (0.72, 0.64, 0.55), 0.5),
        ),
        walls=((0.92, 0.82, 0.70), (0.85, 0.75, 0.75), (0.95, 0.95, 0.90)),
        required=(sideboard,),
        optional=(painting, window, plant, bookshelf),
        centre=(dining_set,),
    ),
    "office": RoomStyle(
        floors=(_carpet((0.45, 0.48, 0.52), 0.3), _carpet((0.35, 0.42, 0.55), 0.3)),
        walls=((0.90, 0.90, 0.90), (0.80, 0.84, 0.88), (0.88, 0.90, 0.82)),
        required=(desk, bookshelf),
        optional=(filing_cabinet, bookshelf, plant, window),
    ),
    "hallway": RoomStyle(
        floors=(
            _tiles((0.6, 0.58, 0.55), (0.5, 0.48, 0.45), 0.6),
            _planks((0.68, 0.52, 0.36), (0.62, 0.47, 0.32)),
        ),
        walls=((0.96, 0.96, 0.94), (0.90, 0.88, 0.84)),
        required=(shoe_cabinet,),
        optional=(painting, painting, plant),
        min_area=3.0,
    ),
    "laundry": RoomStyle(
        floors=(_carpet((0.62, 0.62, 0.60), 0.4), _tiles((0.7, 0.7, 0.72), (0.55, 0.55, 0.58), 0.3)),
        walls=((0.86, 0.88, 0.90), (0.93, 0.93, 0.88)),
        required=(washer, washer, laundry_shelf),
        optional=(window,),
        min_area=3.0,
    ),
}
