"""Segmentation on images whose right answer is known by construction."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flatcell.vision.segment import NoFabricError, segment


def canvas(size: int = 256) -> np.ndarray:
    return np.zeros((size, size, 3), dtype=np.uint8)


def test_square_of_known_area() -> None:
    img = canvas()
    img[60:160, 80:200] = 230  # 100 × 120 = 12,000 px
    seg = segment(img)
    # The 5×5 elliptical opening rounds the four corners off: 2 px each.
    assert seg.area_px == pytest.approx(12_000, abs=8)
    assert seg.centroid == pytest.approx((139.5, 109.5), abs=0.01)
    assert seg.coverage(16_000) == seg.area_px / 16_000 == pytest.approx(0.75, abs=1e-3)
    assert (seg.seg[seg.mask == 0] == 0).all()
    assert (seg.seg[70, 90] == 230).all()


def test_rotated_quad_area_and_centroid() -> None:
    img = canvas()
    quad = cv2.boxPoints(((128.0, 120.0), (110.0, 80.0), 33.0)).astype(np.float32)
    cv2.fillPoly(img, [np.round(quad).astype(np.int32)], (220, 220, 220))
    drawn = int((img[..., 0] > 0).sum())
    seg = segment(img)
    assert seg.area_px == pytest.approx(drawn, rel=0.005)
    assert seg.area_px == pytest.approx(110 * 80, rel=0.04)  # rasterising adds the rim
    assert seg.centroid == pytest.approx((128.0, 120.0), abs=0.6)


def test_noise_and_a_stray_blob_do_not_count() -> None:
    rng = np.random.default_rng(3)
    img = canvas()
    img[50:150, 50:150] = 210
    img[200:215, 200:215] = 255  # a stray bright blob, 225 px
    noisy = np.clip(img.astype(np.int16) + rng.normal(0, 8, img.shape), 0, 255).astype(np.uint8)
    seg = segment(noisy)
    assert seg.area_px == pytest.approx(10_000, rel=0.01)
    assert seg.mask[205, 205] == 0
    assert seg.mask[100, 100] == 1


def test_wrinkle_shading_stays_inside_the_mask() -> None:
    img = canvas()
    _yy, xx = np.mgrid[0:100, 0:100]
    img[60:160, 60:160] = (170 + 60 * np.sin(xx / 5.0))[..., None].astype(np.uint8)
    assert segment(img).area_px == pytest.approx(10_000, rel=0.01)


@pytest.mark.parametrize("kind", ["black", "noise", "dim", "speck"])
def test_no_fabric_is_refused(kind: str) -> None:
    rng = np.random.default_rng(0)
    img = canvas()
    if kind == "noise":
        img = rng.integers(0, 30, img.shape, dtype=np.uint8)
    elif kind == "dim":
        img[50:150, 50:150] = 20  # barely above the black table
    elif kind == "speck":
        img[10:14, 10:14] = 255
    with pytest.raises(NoFabricError, match="no fabric found"):
        segment(img)
