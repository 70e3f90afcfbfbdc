"""The networks' crop: points go in and come back to the same pixels, and the crop's images
put each source pixel where the point conversion says."""

from __future__ import annotations

import numpy as np
import pytest

from flatcell.learning.crop import Crop
from flatcell.learning.data import crop_for, preprocess


def cloth_mask(x0: int, y0: int, w: int, h: int, side: int = 256) -> np.ndarray:
    m = np.zeros((side, side), np.uint8)
    m[y0:y0 + h, x0:x0 + w] = 1
    return m


@pytest.mark.parametrize("size", [64, 96, 128])
@pytest.mark.parametrize("box", [(70, 60, 120, 110), (0, 0, 90, 90), (150, 170, 106, 86),
                                 (40, 30, 190, 180)])
def test_crop_then_uncrop_returns_points_to_the_same_pixels(size: int, box: tuple) -> None:
    crop = Crop.around(cloth_mask(*box), size, min_side=160)
    rng = np.random.default_rng(size)
    pts = rng.uniform(0, 255, size=(50, 2))
    np.testing.assert_allclose(crop.to_source(crop.to_net(pts)), pts, atol=1e-9)
    np.testing.assert_allclose(crop.from_unit(crop.to_unit(pts)), pts, atol=1e-9)
    ints = rng.integers(0, 256, size=(50, 2))
    assert (np.rint(crop.from_unit(crop.to_unit(ints))) == ints).all()


def test_the_crop_holds_the_whole_cloth_with_a_margin() -> None:
    small = Crop.around(cloth_mask(80, 90, 100, 70), 64, min_side=160)
    assert small.side == 160 and small.scale == 64 / 160
    lo, hi = small.to_net(np.array([[80, 90], [179, 159]]))
    assert (lo >= 0).all() and (hi <= 63).all()
    big = Crop.around(cloth_mask(40, 30, 190, 180), 64, min_side=160)
    assert big.side == 190 + 12  # grown past min_side to keep the margin


def test_a_marked_pixel_lands_where_to_net_says() -> None:
    """The image resize and the point conversion agree: a bright blob at a source point has its
    centre of mass, in the network's input, at to_net of that point."""
    mask = cloth_mask(60, 70, 130, 120)
    crop = crop_for(mask, 64, 160)
    for point in [(100.0, 120.0), (75.0, 80.0), (180.0, 185.0)]:
        img = np.zeros((256, 256, 3), np.uint8)
        x, y = int(point[0]), int(point[1])
        img[y - 2:y + 3, x - 2:x + 3] = 255
        grey, m, cands = preprocess(img, mask, np.array([point]), crop)
        ys, xs = np.nonzero(grey)
        centre = np.array([(xs * grey[ys, xs]).sum(), (ys * grey[ys, xs]).sum()]) / grey.sum()
        np.testing.assert_allclose(centre, crop.to_net(np.array(point)), atol=0.1)
        assert cands.sum() == 1 and tuple(np.argwhere(cands)[0][::-1]) == tuple(
            np.rint(crop.to_net(np.array(point))).astype(int))
        assert m.sum() > 0


def test_a_flip_of_the_input_is_one_minus_the_action() -> None:
    crop = Crop.whole(256, 64)
    pts = np.array([[10.0, 20.0], [255.0, 0.0], [127.5, 200.0]])
    mirrored = np.column_stack([255.0 - pts[:, 0], pts[:, 1]])
    np.testing.assert_allclose(crop.to_unit(mirrored)[:, 0], 1 - crop.to_unit(pts)[:, 0])


def test_no_crop_is_the_whole_image() -> None:
    crop = crop_for(cloth_mask(60, 70, 130, 120), 128, None)
    assert (crop.x0, crop.y0, crop.side) == (0, 0, 256)
