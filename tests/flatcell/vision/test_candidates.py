"""The candidate grid: spacing, mask membership, the centre band and the side labels."""

from __future__ import annotations

import numpy as np

from flatcell.vision.candidates import grid_candidates
from flatcell.vision.maps import candidate_map, draw_points, grasp_map


def square_mask() -> np.ndarray:
    mask = np.zeros((256, 256), dtype=np.uint8)
    mask[40:200, 40:200] = 1  # x, y in [40, 199]; centroid x = 119.5
    return mask


def test_grid_on_a_square_is_exact() -> None:
    cands = grid_candidates(square_mask(), 119.5, spacing_px=10, band_px=20)
    # Grid x/y values 45, 55, …, 195 (16 values) lie on the square; the band drops |x−119.5| ≤ 10.
    xs = np.arange(45, 200, 10)
    left_xs = xs[xs < 109.5]
    right_xs = xs[xs > 129.5]
    assert len(cands.left) == len(left_xs) * 16
    assert len(cands.right) == len(right_xs) * 16
    assert set(np.unique(cands.left[:, 0])) == set(left_xs)
    assert set(np.unique(cands.right[:, 0])) == set(right_xs)
    assert not np.any(np.abs(cands.all[:, 0] - 119.5) <= 10)


def test_every_candidate_lies_on_the_mask() -> None:
    mask = np.zeros((256, 256), dtype=np.uint8)
    yy, xx = np.mgrid[0:256, 0:256]
    mask[(xx - 128) ** 2 + (yy - 128) ** 2 < 70**2] = 1
    cands = grid_candidates(mask, 128.0, spacing_px=12, band_px=12)
    assert len(cands.left) > 20 and len(cands.right) > 20
    assert (mask[cands.all[:, 1], cands.all[:, 0]] == 1).all()
    assert (cands.left[:, 0] < 122).all() and (cands.right[:, 0] > 134).all()
    steps = np.diff(np.unique(cands.all[:, 1]))
    assert (steps == 12).all()


def test_zero_band_splits_at_the_line() -> None:
    cands = grid_candidates(square_mask(), 120.0, spacing_px=10, band_px=0)
    assert len(cands.left) + len(cands.right) == 16 * 16


def test_maps() -> None:
    cands = grid_candidates(square_mask(), 119.5, spacing_px=10, band_px=20)
    cmap = candidate_map((256, 256), cands.all)
    assert cmap.sum() == len(cands.all)
    assert cmap[cands.left[0][1], cands.left[0][0]] == 1
    g = grasp_map((256, 256), [(50, 60), (180, 60)], radius_px=3)
    assert g[60, 50] == 1 and g[60, 180] == 1 and g[60, 115] == 0
    assert g.sum() == 2 * 29  # a radius-3 disc has 29 pixels
    rgb = draw_points(np.zeros((256, 256), np.uint8), [(50, 60)], [(180, 60)])
    assert tuple(rgb[60, 50]) == (0, 200, 0) and tuple(rgb[60, 180]) == (220, 0, 0)
