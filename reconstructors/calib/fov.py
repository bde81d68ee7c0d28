"""Focal length and field of view of a pinhole camera, on the image's longer side."""

from __future__ import annotations

import math


def fov_deg(focal: float, width: int, height: int) -> float:
    """The field of view (degrees) across the longer image side of a camera with focal length ``focal`` (px)."""
    return math.degrees(2.0 * math.atan(0.5 * max(width, height) / focal))


def focal_for_fov(fov: float, width: int, height: int) -> float:
    """The focal length (px) that gives a ``fov``-degree field of view across the longer image side."""
    return 0.5 * max(width, height) / math.tan(math.radians(fov) / 2.0)
