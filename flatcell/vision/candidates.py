"""Manipulation-point candidates: a uniform grid over the mask minus a centre band (Fig. 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CandidateSet:
    left: np.ndarray  # (N, 2) int (x, y), the left arm's points
    right: np.ndarray  # (M, 2) int (x, y), the right arm's points
    center_x: float  # the vertical line through the mask centroid
    spacing_px: int = 0  # the grid's (0: not known)

    @property
    def all(self) -> np.ndarray:
        return np.concatenate([self.left, self.right], axis=0)


def grid_candidates(
    mask: np.ndarray, center_x: float, *, spacing_px: int, band_px: int
) -> CandidateSet:
    """Grid points (spacing_px apart, offset half a spacing from the origin) that lie on the mask.

    Points within band_px/2 of the vertical line through the centroid are dropped, as the
    paper does; the rest are left (x < line) or right (x > line). Left and right are in the
    image: the left arm takes points on the image's left half.
    """
    h, w = mask.shape
    offset = spacing_px // 2
    ys, xs = np.mgrid[offset:h:spacing_px, offset:w:spacing_px]
    xs, ys = xs.ravel(), ys.ravel()
    on = mask[ys, xs] > 0
    xs, ys = xs[on], ys[on]
    half = band_px / 2.0
    left = xs < center_x - half
    right = xs > center_x + half
    as_points = lambda sel: np.stack([xs[sel], ys[sel]], axis=1).astype(np.int32)  # noqa: E731
    return CandidateSet(left=as_points(left), right=as_points(right), center_x=center_x,
                        spacing_px=spacing_px)


def nearest(points: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The point of ``points`` (N, 2) closest to ``goal`` (2,): snapping to a candidate."""
    return points[int(np.argmin(np.linalg.norm(points - goal, axis=1)))]
