"""How closely MuJoCo Warp's ray-cast images match MuJoCo's GL images of the same poses.

The metric, per pair of image batches (uint8, any shape, compared element by element):

- ``mean_abs_error``: mean absolute difference per pixel channel, on the 0-255 scale. Shading differences
  (Warp lights per pixel, GL per vertex) and texture filtering give about 0.5 at 64 px.
- ``psnr_db``: peak signal-to-noise ratio of the pair, from the mean squared error.
- ``mismatch_fraction``: the share of pixels whose largest channel difference exceeds :data:`MISMATCH_LEVEL`: a
  different surface seen at that pixel (an edge a pixel off, a missing object), not a shading difference.

:data:`AGREEMENT_LIMITS` are the thresholds that tests and benchmarks hold a batch of both renderers' panoramas
to: three or more times the values measured on the CPU-scale scenes (docs/BENCHMARKS.md), so that a real
divergence (a wrong camera frame, a lost texture, an upside-down row order) fails while renderer noise passes.
The semantic check, a room-type probe trained on GL images and scored on Warp images of the same poses, is in
:mod:`probes.render_agreement`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

MISMATCH_LEVEL = 32  # a channel difference above this (of 255) means another surface, not other shading


@dataclass(frozen=True)
class Agreement:
    """Pixel agreement of two renders of the same poses (see the module docstring)."""

    mean_abs_error: float
    psnr_db: float
    mismatch_fraction: float

    def within(self, limits: Agreement) -> bool:
        """Whether every figure is at least as good as ``limits``' (lower errors, higher PSNR)."""
        return (
            self.mean_abs_error <= limits.mean_abs_error
            and self.psnr_db >= limits.psnr_db
            and self.mismatch_fraction <= limits.mismatch_fraction
        )

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


# For a batch of panoramas over several scenes (ImageNav-v1's 90-degree views; 16 panoramas of scenes 0, 5, 40, 80):
# measured 1.28 / 34.4 dB / 0.013 at 16 px, 0.99 / 37.4 / 0.0063 at 32 px, 0.78 / 40.3 / 0.0024 at 64 px (a
# pixel covers more of the scene than with v0's 45-degree views, so more pixels hold an edge). The controls, views
# in the wrong order or upside down, give 28-59 / 10-14 dB / 0.39-0.66.
AGREEMENT_LIMITS = Agreement(mean_abs_error=4.0, psnr_db=29.0, mismatch_fraction=0.04)


def image_agreement(reference: np.ndarray, other: np.ndarray) -> Agreement:
    """The :class:`Agreement` of two uint8 image batches of the same shape, channels last."""
    if reference.shape != other.shape:
        raise ValueError(f"image shapes differ: {reference.shape} vs {other.shape}; render the same poses and size")
    if reference.dtype != np.uint8 or other.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {reference.dtype} and {other.dtype}")
    diff = np.abs(reference.astype(np.int16) - other.astype(np.int16))
    mse = float(np.mean(diff.astype(np.float64) ** 2))
    psnr = math.inf if mse == 0 else 10.0 * math.log10(255.0**2 / mse)
    return Agreement(
        mean_abs_error=float(diff.mean()),
        psnr_db=psnr,
        mismatch_fraction=float((diff.max(axis=-1) > MISMATCH_LEVEL).mean()),
    )


def random_poses(navigable: np.ndarray, cell_size: float, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` (x, y, yaw) rows at cell centres of the navigable grid, headings uniform."""
    rows, cols = np.nonzero(navigable)
    picks = rng.integers(len(rows), size=count)
    return np.column_stack(
        [(cols[picks] + 0.5) * cell_size, (rows[picks] + 0.5) * cell_size, rng.uniform(-math.pi, math.pi, count)]
    )


def render_pairs(config, scene_ids: list[int], per_scene: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """GL and Warp panoramas (n, 4, H, W, 3) of the same random poses in the scenes of an ImageNav config."""
    from pipeline.envs.imagenav.config import make_config
    from pipeline.envs.imagenav.env import Scene, load_apartment

    cfg = make_config(config)
    gl_cfg, warp_cfg = dataclasses.replace(cfg, renderer="gl"), dataclasses.replace(cfg, renderer="warp")
    rng = np.random.default_rng(seed)
    gl, warp = [], []
    for scene_id in scene_ids:
        apt = load_apartment(cfg.scene_seed, scene_id, cfg.layout)
        gl_scene, warp_scene = Scene(scene_id, apt, gl_cfg), Scene(scene_id, apt, warp_cfg)
        poses = random_poses(gl_scene.navigable, apt.cell_size, per_scene, rng)
        gl.append(gl_scene.render_poses(poses, cfg.eye_height))
        warp.append(warp_scene.render_poses(poses, cfg.eye_height))
        gl_scene.close()
        warp_scene.close()
    return np.concatenate(gl), np.concatenate(warp)
