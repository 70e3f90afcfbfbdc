"""The confidence check: each reason to refuse, on masks whose answer is known."""

from __future__ import annotations

import numpy as np

from flatcell.perception import perceive
from flatcell.vision.confidence import Trust
from flatcell.vision.segment import segment

FULL = 128 * 128


def cloth(x0: int, y0: int, w: int = 128, h: int = 128, *, size: int = 256) -> np.ndarray:
    img = np.zeros((size, size, 3), np.uint8)
    img[max(y0, 0):y0 + h, max(x0, 0):x0 + w] = 230
    return img


def test_a_whole_cloth_in_view_is_trusted() -> None:
    assert perceive(cloth(64, 64, 120, 100), full_area_px=FULL).refusal is None


def test_a_cloth_leaving_the_view_is_refused() -> None:
    seen = perceive(cloth(180, 64, 128, 100), full_area_px=FULL)
    assert seen.refusal is not None and "right edge" in seen.refusal


def test_a_mask_far_smaller_or_larger_than_the_flat_cloth_is_refused() -> None:
    small = perceive(cloth(100, 100, 50, 50), full_area_px=FULL).refusal
    assert small is not None and "15% of the flat fabric" in small
    large = perceive(cloth(40, 40, 170, 170), full_area_px=FULL).refusal
    assert large is not None and "more than the cloth" in large


def test_the_tables_own_texture_taken_for_fabric_is_refused() -> None:
    rng = np.random.default_rng(0)
    img = (rng.random((256, 256, 3)) * 60 + 100).astype(np.uint8)  # a speckled table
    inside = np.zeros((256, 256), np.uint8)
    inside[64:192, 64:192] = 1
    from dataclasses import replace

    seg = replace(segment(cloth(64, 64)), mask=inside)  # a mask over the table's own speckle
    reason = Trust().texture(img, seg)
    assert reason is not None and "looks like the table" in reason
    assert Trust().texture(cloth(64, 64), segment(cloth(64, 64))) is None


def test_a_jump_no_pull_can_make_is_refused_and_a_pull_is_not() -> None:
    before = perceive(cloth(40, 64, 110, 110), full_area_px=FULL)
    pulled = perceive(cloth(52, 60, 118, 112), full_area_px=FULL, last=before.segmentation)
    assert pulled.refusal is None
    jumped = perceive(cloth(140, 64, 110, 110), full_area_px=FULL, last=before.segmentation)
    assert jumped.refusal is not None and "jumped" in jumped.refusal


def test_fabric_in_pieces_too_far_apart_to_join_is_refused() -> None:
    """Against the empty table, two pieces of fabric far apart (two garments, or a print the
    segmentation could not join): the mask is one of them, and is not acted on."""
    from flatcell.vision.background import segment_on
    from tests.flatcell.vision.test_background import grey_table

    grey, table = grey_table()
    one, two = grey.copy(), grey.copy()
    one[40:110, 30:100] = 40
    two[40:110, 30:100] = two[150:220, 150:220] = 40
    whole, split = segment_on(one, table), segment_on(two, table)
    assert whole.largest_share == 1.0 and Trust().pieces(whole) is None
    assert split.largest_share == 0.5
    assert "one piece of several" in (Trust().check(two, split, 70 * 70) or "")
