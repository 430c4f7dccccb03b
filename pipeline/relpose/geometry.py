"""Pair labels from stored poses, and the circular strip a panorama becomes.

Conventions (the env's, :func:`pipeline.envs.imagenav.oracle.goal_in_agent_frame`): a pose is (x, y, yaw) with
yaw counter-clockwise from +x; the bearing of B from A is counter-clockwise from A's heading, in [-pi, pi).

The strip: view k looks along yaw + k * 90 degrees and its image columns run clockwise (left to right), so the
views side by side in the order 0, 3, 2, 1 form one strip whose columns run clockwise without a seam, and which
wraps around. Column c of a strip of C columns looks along ``yaw + pi/4 - (c + 0.5) * 2 pi / C``. Turning the
agent counter-clockwise by one column's angle shifts its strip one column to the right (circularly), so the
direction of B is a column index of A's strip and the relative yaw a circular shift between the strips.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.rules import goal_in_agent_frame

STRIP_ORDER = (0, 3, 2, 1)  # the views, left to right, in a seamless clockwise strip


def relative_pose(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bearing, distance, yaw) of poses ``b`` seen from poses ``a`` (both (..., 3)): B's direction
    counter-clockwise from A's heading, their distance in metres, and B's heading minus A's, wrapped. Bearing and
    distance are the env's own goal labels (``rules.goal_in_agent_frame``), so a stored pose pair and the env's
    ``info.goal_bearing`` agree to the bit."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    shape = np.broadcast_shapes(a.shape, b.shape)[:-1]
    a, b = np.broadcast_to(a, (*shape, 3)).reshape(-1, 3), np.broadcast_to(b, (*shape, 3)).reshape(-1, 3)
    distance, bearing = goal_in_agent_frame(a, b)
    return bearing.reshape(shape), distance.reshape(shape), wrap_angle(b[:, 2] - a[:, 2]).reshape(shape)


def to_strip(views: np.ndarray) -> np.ndarray:
    """(..., 4, H, W, 3) views -> (..., H, 4W, 3) strip in :data:`STRIP_ORDER`."""
    ordered = views[..., list(STRIP_ORDER), :, :, :]
    return np.concatenate([ordered[..., k, :, :, :] for k in range(4)], axis=-2)


def angle_to_column(angle: np.ndarray, columns: int) -> np.ndarray:
    """The (fractional) strip column, in [0, columns), that looks along ``angle`` (radians, CCW from heading)."""
    step = 2 * math.pi / columns
    return ((math.pi / 4 - np.asarray(angle)) / step - 0.5) % columns


def column_to_angle(column: np.ndarray, columns: int) -> np.ndarray:
    """Inverse of :func:`angle_to_column`: the heading-relative angle of a (fractional) column, wrapped."""
    return wrap_angle(math.pi / 4 - (np.asarray(column) + 0.5) * 2 * math.pi / columns)


def yaw_to_shift(yaw: np.ndarray, columns: int) -> np.ndarray:
    """The circular shift (fractional columns, in [0, columns)) of B's strip against A's for relative yaw:
    the same world direction sits ``yaw / step`` columns further right in B's strip."""
    return (np.asarray(yaw) / (2 * math.pi / columns)) % columns


def shift_to_yaw(shift: np.ndarray, columns: int) -> np.ndarray:
    """Inverse of :func:`yaw_to_shift`, wrapped."""
    return wrap_angle(np.asarray(shift) * 2 * math.pi / columns)
