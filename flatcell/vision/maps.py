"""The network inputs and targets as images: I_candidates and I_grasp (Figure 5b, 5c)."""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from flatcell.colours import LEFT_RGB, RIGHT_RGB


def candidate_map(shape: tuple[int, int], points: np.ndarray) -> np.ndarray:
    """uint8 {0,1}: one pixel per candidate. The PN max-pools this map, so one pixel suffices."""
    out = np.zeros(shape, dtype=np.uint8)
    if len(points):
        out[points[:, 1], points[:, 0]] = 1
    return out


def grasp_map(
    shape: tuple[int, int], points: Iterable[tuple[float, float]], *, radius_px: int
) -> np.ndarray:
    """uint8 {0,1}: a filled disc of radius_px around each chosen point (the PN's target)."""
    out = np.zeros(shape, dtype=np.uint8)
    for x, y in points:
        cv2.circle(out, (int(round(x)), int(round(y))), radius_px, 1, thickness=-1)
    return out


def draw_points(
    image: np.ndarray,
    left: Iterable[tuple[float, float]] = (),
    right: Iterable[tuple[float, float]] = (),
    *,
    radius_px: int = 3,
) -> np.ndarray:
    """An RGB copy of image with left points green and right points red."""
    rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB) if image.ndim == 2 else image[..., :3].copy()
    for colour, pts in ((LEFT_RGB, left), (RIGHT_RGB, right)):
        for x, y in pts:
            cv2.circle(rgb, (int(round(x)), int(round(y))), radius_px, colour, thickness=-1)
    return rgb
