"""The one angle wrap every env and scripted policy shares (no imports beyond ``math``, so anything may use it)."""

from __future__ import annotations

import math


def wrap_angle(angle: float) -> float:
    """``angle`` in radians wrapped to [-pi, pi); also elementwise on numpy arrays."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
