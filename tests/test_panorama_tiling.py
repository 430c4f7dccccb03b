"""The 4 panorama views tile the full circle, in GL and in Warp: each camera sees 90 degrees, and a landmark on
the edge between two neighbouring views appears at the right edge of view k + 1 and the left edge of view k."""

import dataclasses
import math

import numpy as np
import pytest

from pipeline.envs.imagenav.apartment import Geom
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import Scene, load_apartment
from pipeline.envs.warp_rendering import warp_available

RES = 32
EYE = 1.25
POLE_DISTANCE = 1.5  # poles 0.12 m wide: 4.6 degrees, wider than a pixel (2.8 degrees at 32 px)


def _pole_scene(renderer: str, bearings: list[float]) -> Scene:
    """An apartment emptied of every geom but red poles at ``bearings`` (radians, counter-clockwise from +x)
    around its centre, so each view sees nothing else: red pixels are the poles."""
    cfg = ImageNavConfig(resolution=RES, renderer=renderer)
    apt = load_apartment(cfg.scene_seed, 0, cfg.layout)
    cx, cy = apt.width / 2, apt.height / 2
    poles = [
        Geom(
            "box",
            (cx + POLE_DISTANCE * math.cos(b), cy + POLE_DISTANCE * math.sin(b), EYE),
            (0.06, 0.06, 0.5),
            (1, 0, 0, 1),
            0,
            "pole",
        )
        for b in bearings
    ]
    return Scene(0, dataclasses.replace(apt, geoms=poles), cfg)


def _red_columns(view: np.ndarray) -> np.ndarray:
    """Columns of one (H, W, 3) view where a red pole shows."""
    v = view.astype(np.int32)
    red = (v[..., 0] > 100) & (v[..., 1] < 60) & (v[..., 2] < 60)
    return np.flatnonzero(red.any(axis=0))


RENDERERS = ["gl", pytest.param("warp", marks=pytest.mark.skipif(not warp_available(), reason="no mujoco-warp"))]


def _runs(columns: np.ndarray) -> list[float]:
    """Mean column of each contiguous run of red columns (one run per pole)."""
    if not columns.size:
        return []
    splits = np.flatnonzero(np.diff(columns) > 1) + 1
    return [float(run.mean()) for run in np.split(columns, splits)]


@pytest.mark.parametrize("renderer", RENDERERS)
def test_a_landmark_on_a_shared_edge_shows_at_both_neighbouring_edges(renderer):
    # View k looks along yaw + k * 90 degrees, so the edge it shares with view k + 1 lies at yaw + k * 90 + 45:
    # a pole there shows at the left edge of view k and the right edge of view k + 1, for every k.
    yaw = 0.3
    scene = _pole_scene(renderer, [yaw + math.radians(45 + 90 * k) for k in range(4)])
    views = scene.render(scene.apartment.width / 2, scene.apartment.height / 2, yaw, EYE)
    scene.close()
    for k in range(4):
        left_of_k, right_of_next = _red_columns(views[k]), _red_columns(views[(k + 1) % 4])
        assert left_of_k.size and left_of_k.min() == 0, (k, left_of_k)
        assert right_of_next.size and right_of_next.max() == RES - 1, (k, right_of_next)
        assert all(c <= 2 or c >= RES - 3 for c in left_of_k), (k, left_of_k)  # nothing mid-view


@pytest.mark.parametrize("renderer", RENDERERS)
def test_each_view_spans_ninety_degrees_and_every_bearing_is_seen_once(renderer):
    # A pole every 30 degrees, none on an edge: each view shows exactly 3, at the columns a 90-degree pinhole
    # camera puts them (column centre = W/2 * (1 - tan(offset)), offset counter-clockwise from the view's axis).
    # With v0's 45-degree cameras each view would show 1 and the other 8 poles would be seen by none.
    bearings = [math.radians(10 + 30 * i) for i in range(12)]
    scene = _pole_scene(renderer, bearings)
    views = scene.render(scene.apartment.width / 2, scene.apartment.height / 2, 0.0, EYE)
    scene.close()
    for k in range(4):
        offsets = [(b - k * math.pi / 2 + math.pi) % (2 * math.pi) - math.pi for b in bearings]
        expected = sorted(RES / 2 * (1 - math.tan(o)) for o in offsets if abs(o) < math.pi / 4)
        seen = _runs(_red_columns(views[k]))
        assert len(seen) == len(expected) == 3, (k, seen, expected)
        np.testing.assert_allclose(np.array(seen) + 0.5, expected, atol=1.5)


def test_the_cameras_carry_a_ninety_degree_field_of_view():
    cfg = ImageNavConfig(resolution=RES)
    scene = Scene(0, load_apartment(cfg.scene_seed, 0, cfg.layout), cfg)
    np.testing.assert_allclose(scene.model.cam_fovy, [90.0] * 4)
    scene.close()
