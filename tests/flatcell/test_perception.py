"""What a policy sees: `perceive` on images whose answer is known by construction (drawn shapes,
`flatcell.synth` fabrics) and on one real render of the simulated cell."""

from __future__ import annotations

import os
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from flatcell.config import Settings
from flatcell.perception import Perception, PerceptionSettings, perceive
from flatcell.synth import synth_fabric
from flatcell.vision.segment import NoFabricError
from tests.helpers import shared_sim_library

FULL = 16_384  # the flat fabric's area in pixels (Settings' default)


def rectangle(background: int = 0) -> np.ndarray:
    img = np.full((256, 256, 3), background, dtype=np.uint8)
    img[60:180, 40:140] = 225  # 120 rows × 100 columns = 12,000 px; centre (89.5, 119.5)
    return img


def grid_points_on(mask: np.ndarray, spacing: int) -> set[tuple[int, int]]:
    """Every (x, y) of the grid (spacing apart, half a spacing in) that lies on the mask."""
    h, w = mask.shape
    return {(x, y) for y in range(spacing // 2, h, spacing) for x in range(spacing // 2, w, spacing)
            if mask[y, x]}


def as_set(points: np.ndarray) -> set[tuple[int, int]]:
    return {(int(x), int(y)) for x, y in points}


def check_candidates(seen: Perception, spacing: int, band: int) -> None:
    """The candidate contract a labeller and a policy rely on, checked point by point."""
    c, mask = seen.candidates, seen.segmentation.mask
    line = seen.segmentation.centroid[0]
    assert c.center_x == line
    assert len(c.left) > 0 and len(c.right) > 0
    pts = c.all
    assert (mask[pts[:, 1], pts[:, 0]] == 1).all()  # on the fabric
    assert (pts % spacing == spacing // 2).all()  # on the grid
    assert (c.left[:, 0] < line - band / 2).all()  # left of the band: the left arm's
    assert (c.right[:, 0] > line + band / 2).all()
    # Nothing is lost either: every grid point on the fabric outside the band is offered once.
    expected = {p for p in grid_points_on(mask, spacing) if abs(p[0] - line) > band / 2}
    assert as_set(c.left) | as_set(c.right) == expected
    assert len(pts) == len(expected)


@pytest.mark.parametrize("background", [0, 25])  # a black table, and a dark grey one
def test_coverage_of_a_drawn_rectangle(background: int) -> None:
    seen = perceive(rectangle(background), full_area_px=FULL)
    # 12,000 px less the 2 px per corner that the segmenter's 5×5 opening rounds off.
    assert seen.segmentation.area_px == pytest.approx(12_000, abs=8)
    assert seen.coverage == seen.segmentation.area_px / FULL == pytest.approx(12_000 / FULL,
                                                                               abs=1e-3)
    assert seen.segmentation.centroid == pytest.approx((89.5, 119.5), abs=0.01)
    assert perceive(rectangle(background), full_area_px=24_000).coverage == \
        pytest.approx(0.5, abs=1e-3)  # coverage is over the flat area the caller gives


def test_segmented_image_keeps_the_fabric_and_blacks_out_the_rest() -> None:
    img = rectangle(background=25)
    seen = perceive(img, full_area_px=FULL)
    on = seen.segmentation.mask == 1
    assert (seen.segmentation.seg[~on] == 0).all()
    assert (seen.segmentation.seg[on] == img[on]).all()
    assert seen.image is img  # the image the policy sees is the one observed


@pytest.mark.parametrize("seed", range(6))
def test_coverage_of_synthetic_fabrics_matches_their_outline(seed: int) -> None:
    fabric = synth_fabric(seed)
    drawn = np.zeros((256, 256), np.uint8)
    cv2.fillPoly(drawn, [np.round(fabric.polygon).astype(np.int32)], 1)
    seen = perceive(fabric.image, full_area_px=FULL)
    mask = seen.segmentation.mask.astype(bool)
    iou = (mask & drawn.astype(bool)).sum() / (mask | drawn.astype(bool)).sum()
    assert iou > 0.99  # the wrinkle shading and the noise stay inside one clean mask
    # The polygon's exact area; the mask also holds the rasterised rim (about 1.5 %).
    assert seen.coverage == pytest.approx(fabric.area_px / FULL, rel=0.03)
    assert seen.coverage == pytest.approx(drawn.sum() / FULL, rel=0.01)


@pytest.mark.parametrize(("spacing", "band"), [(12, 12), (8, 20), (16, 0)])
@pytest.mark.parametrize("seed", [0, 3, 7])
def test_candidates_are_the_grid_on_the_fabric_split_at_the_centroid(
        seed: int, spacing: int, band: int) -> None:
    seen = perceive(synth_fabric(seed).image, full_area_px=FULL,
                    settings=PerceptionSettings(spacing_px=spacing, band_px=band))
    check_candidates(seen, spacing, band)


def test_candidates_of_the_rectangle_exactly() -> None:
    seen = perceive(rectangle(), full_area_px=FULL)  # the default grid: 12 px, a 12 px band
    # Columns 6, 18, … on x ∈ [40, 139]: 42 … 138; the band |x − 89.5| ≤ 6 drops x = 90.
    # Rows 66 … 174 on y ∈ [60, 179]: 10 rows.
    assert sorted(set(seen.candidates.left[:, 0].tolist())) == [42, 54, 66, 78]
    assert sorted(set(seen.candidates.right[:, 0].tolist())) == [102, 114, 126, 138]
    assert sorted(set(seen.candidates.all[:, 1].tolist())) == list(range(66, 175, 12))
    assert len(seen.candidates.left) == len(seen.candidates.right) == 4 * 10


def test_default_grid_is_the_one_the_labelling_page_offers() -> None:
    settings = Settings(_env_file=None)  # type: ignore[call-arg]
    img = synth_fabric(2).image
    default = perceive(img, full_area_px=FULL)
    configured = perceive(img, full_area_px=FULL, settings=PerceptionSettings.of(settings))
    assert as_set(default.candidates.left) == as_set(configured.candidates.left)
    assert as_set(default.candidates.right) == as_set(configured.candidates.right)


def test_a_stray_bright_patch_is_not_fabric() -> None:
    img = rectangle()
    img[200:230, 200:230] = 255  # lint or a reflection, 900 px, apart from the cloth
    seen = perceive(img, full_area_px=FULL)
    assert seen.segmentation.area_px == pytest.approx(12_000, abs=8)
    assert seen.segmentation.centroid == pytest.approx((89.5, 119.5), abs=0.01)
    assert (seen.candidates.all[:, 0] < 140).all() and (seen.candidates.all[:, 1] < 180).all()


@pytest.mark.parametrize("channels", ["grey", "rgba"])
def test_grey_and_rgba_cameras_see_what_rgb_does(channels: str) -> None:
    rgb = synth_fabric(4).image
    other = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY if channels == "grey" else cv2.COLOR_RGB2RGBA)
    a, b = perceive(rgb, full_area_px=FULL), perceive(other, full_area_px=FULL)
    assert (a.segmentation.mask == b.segmentation.mask).all()
    assert a.coverage == b.coverage
    assert (a.candidates.left == b.candidates.left).all()
    assert (a.candidates.right == b.candidates.right).all()


@pytest.mark.parametrize("kind", ["black", "noise", "speck"])
def test_an_image_without_fabric_is_refused(kind: str) -> None:
    img = np.zeros((256, 256, 3), np.uint8)
    if kind == "noise":
        img = np.random.default_rng(0).integers(0, 30, img.shape, dtype=np.uint8)
    elif kind == "speck":
        img[10:16, 10:16] = 255  # 36 px: under 1 % of the image
    with pytest.raises(NoFabricError, match="no fabric found"):
        perceive(img, full_area_px=FULL)


def test_a_float_image_is_refused() -> None:
    with pytest.raises(ValueError, match="uint8"):
        perceive(rectangle().astype(np.float32), full_area_px=FULL)


@pytest.fixture(scope="module")
def rendered() -> Iterator[tuple[Perception, float]]:
    from sim.cell import SimCell

    cell = SimCell("I", library=shared_sim_library())
    try:
        obs = cell.reset(5001, "I", "buckles")
        yield (perceive(obs.image, full_area_px=cell.full_area_px),
               float(obs.info["geometric_coverage"]))
    finally:
        cell.close()


def test_a_render_of_the_cell(rendered: tuple[Perception, float]) -> None:
    seen, geometric = rendered
    # The vision coverage agrees with the cloth mesh projected through the camera.
    assert seen.coverage == pytest.approx(geometric, abs=0.03)
    assert 0.3 < seen.coverage < 0.95  # a deformed start, not a flat cloth
    check_candidates(seen, 12, 12)


def test_a_stored_outline_gives_back_a_background_models_mask() -> None:
    """A dark cloth on a wooden floor, perceived against the empty table's model and stored
    with its outline: perceived again from the outline (what the suggester and RL data do, the
    model not being stored) it is the same cloth; white on black would take the floor."""
    from flatcell.perception import outline, perceive_outlined
    from flatcell.vision.segment import mask_iou
    from sim.cell import SimCell

    cell = SimCell("I", library=shared_sim_library())
    try:
        obs = cell.reset(5002, "I", "buckles", "wood-floor")
        seen = perceive(obs.image, full_area_px=obs.full_area_px, background=obs.background)
    finally:
        cell.close()
    again = perceive_outlined(obs.image, outline(seen.segmentation.mask),
                              full_area_px=obs.full_area_px)
    assert mask_iou(again.segmentation.mask, seen.segmentation.mask) > 0.97
    assert again.coverage == pytest.approx(seen.coverage, abs=0.02)
    assert again.method == "stored outline" and len(again.candidates.all) > 10
    try:
        old = perceive(obs.image, full_area_px=obs.full_area_px).segmentation.mask
        assert mask_iou(old, seen.segmentation.mask) < 0.5
    except NoFabricError:
        pass  # or the old pipeline finds nothing at all
    with pytest.raises(NoFabricError, match="encloses no fabric"):
        perceive_outlined(obs.image, [], full_area_px=obs.full_area_px)
