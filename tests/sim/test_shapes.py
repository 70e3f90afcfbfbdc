"""Cut pieces and the crumpled tier: each piece is one well-made cloth with its own flat area,
its starts are seeded like the square's, and the square is the paper's cloth unchanged."""

from __future__ import annotations

from collections.abc import Iterator

import mujoco
import numpy as np
import pytest

from flatcell.episode import Seeing
from flatcell.perception import perceive
from sim.cell import SimCell
from sim.fabrics import FABRICS
from sim.library import library_key
from sim.scene import SceneConfig
from sim.shapes import SHAPES, piece
from sim.states import COVERAGE_WINDOW, IN_VIEW_MARGIN_PX
from tests.helpers import shared_sim_library

pytestmark = pytest.mark.heavy


@pytest.mark.parametrize("name", SHAPES)
def test_each_piece_is_one_cloth_of_its_area(name: str) -> None:
    p = piece(name)
    assert np.allclose(p.points.mean(0), 0.0, atol=0.01)  # centred
    if p.triangles is not None:
        t = p.triangles
        assert set(np.unique(t)) == set(range(p.nvert))  # no loose vertex
        a, b, c = p.points[t[:, 0]], p.points[t[:, 1]], p.points[t[:, 2]]
        cross = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                 - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))
        assert (cross > 0).all()  # counter-clockwise: normals up, as the grid's
        edges = np.linalg.norm(np.concatenate([b - a, c - b, a - c]), axis=1)
        assert edges.min() > 0.3 * 0.025 and edges.max() < 2.0 * 0.025  # the cloth's spacing
        tex = p.texcoords()
        assert tex.min() >= 0.0 and tex.max() <= 1.0
    expected = {"square": 0.35**2, "rectangle": 0.5 * 0.25, "circle": np.pi * 0.19**2}
    if name in expected:
        assert p.area_m2 == pytest.approx(expected[name], rel=0.01)


def test_the_shirt_front_is_not_symmetric() -> None:
    """The paper's limit is a bilateral structure: the panel has no mirror line."""
    pts = piece("shirt-front").points
    for mirror in (np.array([-1.0, 1.0]), np.array([1.0, -1.0])):
        flipped = pts * mirror
        gap = np.linalg.norm(flipped[:, None] - pts[None], axis=2).min(1)
        assert gap.max() > 0.03


def test_a_piece_is_a_new_library_folder_and_the_squares_keeps_its_name() -> None:
    square = library_key(FABRICS["I"], "buckles", SceneConfig())
    assert library_key(FABRICS["I"], "buckles", SceneConfig(), "square") == square
    assert "-buckles-mj" in square
    circle = library_key(FABRICS["I"], "buckles", SceneConfig(), "circle")
    assert circle != square and "-buckles-circle-mj" in circle


@pytest.fixture(scope="module")
def shaped() -> Iterator[SimCell]:
    # closed here, on the test's thread: a renderer left to the garbage collector may be freed
    # on another thread, where its EGL context cannot be made current (EGL_BAD_ACCESS)
    c = SimCell("I", library=shared_sim_library())
    yield c
    c.close()


@pytest.mark.parametrize("name", ["circle", "shirt-front"])
def test_a_piece_has_its_own_flat_area_and_seeded_starts(shaped: SimCell, name: str) -> None:
    obs = shaped.reset(3, "I", "buckles", shape=name)
    gsd = shaped.calibration.metres_per_pixel_at_table()
    assert shaped.full_area_px == pytest.approx(piece(name).area_m2 / gsd**2, rel=0.04)
    low, high = COVERAGE_WINDOW["buckles"]
    assert low <= obs.info["geometric_coverage"] <= high
    seen = perceive(obs.image, full_area_px=obs.full_area_px)
    assert seen.coverage == pytest.approx(obs.info["geometric_coverage"], abs=0.04)
    state = shaped.save_state()
    snapshot = shaped.snapshot()
    shaped.reset(3, "I", "buckles")  # back to the square: another model
    assert shaped.index.nvert == 225
    shaped.restore(snapshot)  # the snapshot names its piece
    assert shaped.shape == name and np.array_equal(shaped.save_state(), state)
    again = shaped.reset(3, "I", "buckles", shape=name)
    assert np.array_equal(shaped.save_state(), state)
    assert np.array_equal(again.image, obs.image)


def test_a_crumpled_start_is_layered_and_in_its_window(shaped: SimCell) -> None:
    obs = shaped.reset(5, "I", "crumpled")
    low, high = COVERAGE_WINDOW["crumpled"]
    assert low <= obs.info["geometric_coverage"] <= high
    z = shaped.cloth()[:, 2]
    assert z.max() > 0.008  # cloth lying on cloth (a flat one is a 2 mm vertex radius high)
    assert np.isfinite(shaped.data.qpos).all()
    assert shaped.data.time == 0.0 and not shaped.data.eq_active.any()  # no grip left on
    assert all(shaped.data.mocap_pos[shaped.index.mocap[f"{s}_pad"]][2] > 0.1
               for s in ("left", "right"))  # the pads are home, out of the way
    mujoco.mj_forward(shaped.model, shaped.data)


def test_every_start_lies_inside_the_cameras_view(shaped: SimCell) -> None:
    """Seed 5044's corner start touched the picture's right edge (generator s1): the trial was
    refused before its first operation, for every policy. A start is drawn again until the
    cloth lies inside the view by the largest calibration error a picture adds."""
    obs = shaped.reset(5044, "I", "corner")
    assert shaped.in_view(IN_VIEW_MARGIN_PX)
    assert not shaped.in_view(shaped.scene_config.image_size)  # the test can fail: a margin
    assert Seeing()(obs).refusal is None
