"""The simulated camera's appearances: seeded, the clean one unchanged, the state never
touched, and perception finding the cloth on every set."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from flatcell.appearances import APPEARANCE_SETS, HELD_OUT, check_trainable
from flatcell.episode import Seeing
from flatcell.jobs.params import CollectParams, EvaluateParams, GenerateParams
from flatcell.vision.background import MIN_DELTA_E
from sim.appearance import draw
from sim.cell import SimCell

pytestmark = pytest.mark.timeout(900)


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimCell]:
    """A cell with a state library: each start is settled once, then loaded."""
    c = SimCell("I", library=tmp_path_factory.mktemp("library"))
    yield c
    c.close()


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.logical_and(a, b).sum()) / float(np.logical_or(a, b).sum())


def test_the_clean_picture_is_the_papers_render_bit_for_bit(cell: SimCell) -> None:
    before = cell.reset(5003).image
    cell.reset(5003, appearance="studio")
    again = cell.reset(5003, appearance="clean")
    assert again.background is None
    assert np.array_equal(before, again.image)


def test_a_set_draws_the_same_picture_for_a_seed_and_another_for_another() -> None:
    assert draw("varied", 7) == draw("varied", 7)
    assert draw("varied", 7) != draw("varied", 8)
    assert draw("clean", 7).as_dict()["table_texture"] == "plain"


@pytest.mark.parametrize("name", [n for n in APPEARANCE_SETS if n != "clean"])
def test_every_set_changes_the_picture_not_the_cloth(cell: SimCell, name: str) -> None:
    clean = cell.reset(5001)
    cloth = cell.cloth().copy()
    varied = cell.reset(5001, appearance=name)
    assert np.allclose(cell.cloth(), cloth)  # the same settled start
    # the start's coverage window is geometric: no appearance may change which start a seed is
    assert varied.info["geometric_coverage"] == clean.info["geometric_coverage"]
    assert varied.info["appearance"]["set"] == name
    assert varied.background is not None
    assert np.abs(varied.image.astype(int) - clean.image.astype(int)).mean() > 10
    seen = Seeing()(varied)
    assert seen.refusal is None
    assert iou(seen.segmentation.mask, cell.true_mask()) > 0.88
    # the old pipeline may find the table, the cloth or nothing: the new one finds the cloth
    assert abs(seen.coverage - Seeing()(clean).coverage) < 0.08


def test_the_background_model_is_the_empty_table_under_the_sets_own_light() -> None:
    """On the noisiest studio draw of Table 2's seeds, in a cell without a library (the start
    settled under the set): the table's model is captured under the set's own light (a capture
    under the old light left a low side light's shading in it), the flat area measured through
    it is the cloth's, and the start is the clean picture's."""
    c = SimCell("I")
    try:
        studio = c.reset(5021, appearance="studio")
        cloth = c.cloth().copy()
        assert studio.background is not None
        assert np.percentile(studio.background.difference(c.render(cloth=False)), 99) < MIN_DELTA_E
        clean = c.reset(5021)
        assert np.allclose(c.cloth(), cloth)
        assert studio.full_area_px == pytest.approx(clean.full_area_px, rel=0.05)
    finally:
        c.close()


def test_training_jobs_refuse_the_held_out_sets_and_evaluations_take_them() -> None:
    for name in HELD_OUT:
        with pytest.raises(ValueError, match="held out"):
            check_trainable(name)
        with pytest.raises(ValueError, match="held out"):
            GenerateParams(count=1, appearance=name)
        with pytest.raises(ValueError, match="held out"):
            CollectParams(policy="random", trials=1, appearance=name)
        assert EvaluateParams(policies=["random"], appearance=name).appearance == name
    assert GenerateParams(count=1, appearance="varied").appearance == "varied"
