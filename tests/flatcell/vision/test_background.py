"""Segmentation against the empty table, on pictures whose answer is known by construction:
fabric darker than the table, coloured, patterned, on a textured table, and a shadow."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flatcell.perception import perceive
from flatcell.vision.background import BackgroundModel, segment_on
from flatcell.vision.confidence import Trust
from flatcell.vision.segment import NoFabricError, segment


def table(seed: int, *, colour: tuple[int, int, int] = (200, 170, 120),
          grain: float = 12.0, noise: float = 2.0) -> np.ndarray:
    """A light wooden-ish table: a colour, a smooth grain, and per-frame sensor noise."""
    rng = np.random.default_rng(seed)
    base = np.zeros((256, 256, 3), np.float32) + np.array(colour, np.float32)
    ripple = cv2.GaussianBlur(np.random.default_rng(0).random((256, 256)).astype(np.float32),
                              (0, 0), 3.0)
    base += (ripple - ripple.mean())[..., None] * grain * 20
    base += rng.normal(0, noise, base.shape).astype(np.float32)
    return np.clip(base, 0, 255).astype(np.uint8)


def model() -> BackgroundModel:
    return BackgroundModel.fit([table(k) for k in range(4)])


def with_cloth(colour: tuple[int, int, int], *, pattern: bool = False) -> np.ndarray:
    img = table(99)
    cloth = np.zeros((256, 256), np.uint8)
    cloth[70:190, 60:200] = 1  # 120 × 140 = 16,800 px
    img[cloth == 1] = colour
    if pattern:  # stripes in the table's own colour: holes the fill must close
        img[70:190, 60:200][:, ::8] = (200, 170, 120)
    return img


def iou(mask: np.ndarray) -> float:
    truth = np.zeros((256, 256), np.uint8)
    truth[70:190, 60:200] = 1
    return float((mask & truth).sum()) / float((mask | truth).sum())


def test_a_dark_garment_on_a_light_table_is_the_fabric_not_the_table() -> None:
    img = with_cloth((30, 30, 40))
    try:  # the paper's pipeline takes the bright part, the table, or finds nothing
        old = iou(segment(img).mask)
    except NoFabricError:
        old = 0.0
    assert old < 0.2
    assert iou(segment_on(img, model()).mask) > 0.97


@pytest.mark.parametrize("colour", [(240, 150, 170), (40, 120, 60), (250, 250, 250)])
def test_any_colour_differing_from_the_table_segments(colour: tuple[int, int, int]) -> None:
    assert iou(segment_on(with_cloth(colour), model()).mask) > 0.97


def test_a_pattern_in_the_tables_colour_leaves_no_hole() -> None:
    seg = segment_on(with_cloth((30, 30, 40), pattern=True), model())
    assert iou(seg.mask) > 0.97
    assert seg.area_px == pytest.approx(16_800, rel=0.02)


def grey_table() -> tuple[np.ndarray, BackgroundModel]:
    """A plain grey table (the studio set's kind) and its model."""
    rng = np.random.default_rng(0)
    grey = np.full((256, 256, 3), 180, np.uint8)
    return grey, BackgroundModel.fit([np.clip(grey + rng.normal(0, 2, grey.shape), 0, 255)
                                      .astype(np.uint8) for _ in range(3)])


def test_checks_whose_light_squares_are_the_tables_colour_are_one_cloth() -> None:
    """The dark squares of such a print touch only at their corners and come apart (before,
    the mask was one square and the picture was refused): joined, with the light squares
    between them and on the cloth's edge, it is the cloth."""
    img, table = grey_table()
    ys, xs = np.mgrid[60:200, 60:200]
    img[60:200, 60:200][((ys - 60) // 35 + (xs - 60) // 35) % 2 == 0] = 40
    seg = segment_on(img, table)
    truth = np.zeros((256, 256), np.uint8)
    truth[60:200, 60:200] = 1
    # the two light corner squares stay mostly out: a notch open on two sides is the table's
    assert iou_of(seg.mask, truth) > 0.8
    assert seg.mask[100:165, 100:165].all()  # the inner light squares
    assert seg.mask[60:95, 95:130].mean() > 0.7  # a light square on the edge, mostly
    assert seg.largest_share == 1.0 and Trust().check(img, seg, 140 * 140) is None
    assert seg.completed  # its edge there is a guess: no flat area is measured from it
    assert not segment_on(with_cloth((30, 30, 40)), model()).completed  # a plain cloth
    # and the trial view says so beside the outline (each step stores the note)
    note = perceive(img, full_area_px=140 * 140, background=table).outline_note
    assert note is not None and note.startswith("completed")
    assert perceive(with_cloth((30, 30, 40)), full_area_px=140 * 140,
                    background=model()).outline_note is None


def test_a_print_a_little_off_the_tables_colour_stays_with_the_cloth() -> None:
    """A light stripe along the cloth's edge whose colour is under the cut (11 ΔE from the
    table, the cut 12) but touches the dark cloth: the hysteresis keeps it; the cut alone
    leaves it out."""
    img, table = grey_table()
    img[60:200, 60:200] = 40
    img[60:200, 60:95] = (196, 172, 166)
    truth = np.zeros((256, 256), np.uint8)
    truth[60:200, 60:200] = 1
    cut_alone = segment_on(img, table, weak_cut=1.0).mask
    assert float((cut_alone & truth).sum()) / float(truth.sum()) < 0.8
    assert iou_of(segment_on(img, table).mask, truth) > 0.99


def iou_of(mask: np.ndarray, truth: np.ndarray) -> float:
    return float((mask & truth).sum()) / float((mask | truth).sum())


def test_a_shadow_on_the_textured_table_is_not_fabric() -> None:
    img = with_cloth((30, 30, 40))
    shade = img.astype(np.float32)
    shade[200:250, 20:120] *= 0.6  # an arm's shadow on the table, beside the cloth
    seg = segment_on(np.clip(shade, 0, 255).astype(np.uint8), model())
    assert seg.mask[200:250, 20:120].mean() < 0.05
    assert iou(seg.mask) > 0.95


def test_the_empty_table_holds_no_fabric() -> None:
    with pytest.raises(NoFabricError, match="nothing differs from the empty table"):
        segment_on(table(123), model())


def test_a_model_of_another_camera_size_is_refused_in_words() -> None:
    with pytest.raises(ValueError, match="capture it again for this camera"):
        segment_on(cv2.resize(with_cloth((30, 30, 40)), (128, 128)), model())


def test_the_model_round_trips_through_its_file(tmp_path: Path) -> None:
    m = model()
    m.save(tmp_path / "bg.npz")
    again = BackgroundModel.load(tmp_path / "bg.npz")
    img = with_cloth((30, 30, 40))
    assert (segment_on(img, again).mask == segment_on(img, m).mask).all()
