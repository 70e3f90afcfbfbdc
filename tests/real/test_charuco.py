"""Camera-to-table calibration against the simulated cell: a ChArUco board rendered on the
simulated table by the cell's own top camera, whose exact calibration we know."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flatcell.calibration import Calibration
from real.charuco import (
    BoardNotFound,
    CharucoBoard,
    TooFewCorners,
    board_image,
    calibrate_table,
    estimate_intrinsics,
)
from sim.charuco import BoardView, centred_origin, render_board
from sim.scene import CAMERA_FOVY_DEG
from tests.real.helpers import DIST, board_corners_world, cloth_corner_errors_m, distort

# Big squares for the cell's own 256 px: 22 px a square, ~2.7 px a marker bit.
COARSE = CharucoBoard(7, 5, 0.06, 0.045, "DICT_4X4_50")


@pytest.fixture(scope="module")
def view() -> BoardView:
    return render_board(CharucoBoard(), size=1024)


def test_board_image_is_exact() -> None:
    spec = CharucoBoard()
    img = board_image(spec, px_per_square=20, margin_px=10)
    assert img.shape == (7 * 20 + 20, 9 * 20 + 20) and img.dtype == np.uint8
    assert img[0, 0] == 255 and img[10 + 5, 10 + 5] == 0  # white margin, black first square


def test_recovers_the_sim_camera_at_1024(view: BoardView) -> None:
    result = calibrate_table(view.image, CharucoBoard(), view.calibration.K, np.zeros(5),
                             board_origin_world=view.origin)
    cal, true = result.calibration, view.calibration
    assert result.corners == CharucoBoard().n_corners == 48
    assert result.reprojection_px < 0.3
    assert cal.table_z == pytest.approx(view.origin[2])
    errors = cloth_corner_errors_m(true, cal)
    assert errors.max() < 1e-3, f"table-plane error at the cloth corners {errors * 1e3} mm"
    assert np.linalg.norm(cal.center - true.center) < 2e-3
    assert np.degrees(np.arccos((np.trace(cal.R.T @ true.R) - 1) / 2)) < 0.05
    # the cell's 256 px image: the render's calibration resized is the cell's camera
    cell = Calibration.from_mujoco_camera(np.array([0, 0, 1.2]), np.eye(3), CAMERA_FOVY_DEG,
                                          256, 256)
    assert np.allclose(true.resized(256, 256).K, cell.K)
    assert cloth_corner_errors_m(cell, cal.resized(256, 256)).max() < 1e-3
    # the board's corners project where they were detected
    px = cal.world_to_pixel(board_corners_world(CharucoBoard(), view.origin))
    assert np.abs(px - true.world_to_pixel(board_corners_world(CharucoBoard(), view.origin))
                  ).max() < 0.5


@pytest.mark.parametrize("origin", [centred_origin(COARSE), (-0.13, 0.06, 0.003)])
def test_the_cells_own_256_px(origin: tuple[float, float, float]) -> None:
    """The cell's 256 px camera, the board centred and off centre on a thicker card (it should
    cover the cloth's area: a board in one corner of the view extrapolates to ~2 mm)."""
    view = render_board(COARSE, origin=origin, size=256)
    result = calibrate_table(view.image, COARSE, view.calibration.K, None,
                             board_origin_world=origin, table_z=0.0)
    assert result.corners >= 12 and result.reprojection_px < 0.5
    assert result.calibration.table_z == 0.0  # the table under the card, where the cloth lies
    assert cloth_corner_errors_m(view.calibration, result.calibration).max() < 1e-3


def test_lens_distortion_is_taken_out(view: BoardView) -> None:
    K = view.calibration.K
    raw = distort(view.image, K, DIST)
    with_dist = calibrate_table(raw, CharucoBoard(), K, DIST, board_origin_world=view.origin)
    taken_out = cloth_corner_errors_m(view.calibration, with_dist.calibration).max()
    assert taken_out < 0.2e-3
    ignored = calibrate_table(raw, CharucoBoard(), K, None, board_origin_world=view.origin)
    assert cloth_corner_errors_m(view.calibration, ignored.calibration).max() > 3 * taken_out
    assert ignored.reprojection_px > with_dist.reprojection_px


def test_no_board_is_a_clear_error(view: BoardView) -> None:
    with pytest.raises(BoardNotFound, match="no DICT_5X5_100 marker"):
        calibrate_table(view.image[:200, :200], CharucoBoard(), view.calibration.K)
    with pytest.raises(BoardNotFound):  # a different dictionary's markers are not the board
        calibrate_table(view.image, CharucoBoard(dictionary="DICT_4X4_50"), view.calibration.K)
    with pytest.raises(TooFewCorners, match="need 60"):
        calibrate_table(view.image, CharucoBoard(), view.calibration.K, min_corners=60)
    assert issubclass(BoardNotFound, ValueError)
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        CharucoBoard(dictionary="DICT_NOPE")


def test_intrinsics_from_tilted_views() -> None:
    """Homographies of the printed board stand in for photographs at known tilts."""
    spec = CharucoBoard()
    pps, margin = 80, 40
    flat = board_image(spec, pps, margin_px=margin)
    K = np.array([[900.0, 0, 639.5], [0, 900.0, 479.5], [0, 0, 1]])
    m = spec.square_m / pps  # texel centre (i, j) → board ((i + 0.5 − margin)·m, …)
    to_board = np.array([[m, 0, (0.5 - margin) * m], [0, m, (0.5 - margin) * m], [0, 0, 1]])
    middle = np.array([*spec.size_m, 0.0]) / 2
    views = []
    for rx, ry in [(25, 0), (-25, 10), (0, 30), (15, -25), (-20, -20), (30, 20)]:
        R, _ = cv2.Rodrigues(np.radians([rx, ry, 5.0]))
        t = np.array([0.0, 0.0, 0.75]) - R @ middle  # the board's middle on the optical axis
        H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ to_board
        views.append(cv2.warpPerspective(flat, H, (1280, 960), borderValue=40))
    est = estimate_intrinsics([*views, np.zeros((960, 1280), np.uint8)], spec)
    assert est.views == 6 and est.rms_px < 0.5
    assert est.K[0, 0] == pytest.approx(900, rel=0.01)
    assert est.K[1, 1] == pytest.approx(900, rel=0.01)
    assert est.K[0, 2] == pytest.approx(639.5, abs=5) and est.K[1, 2] == pytest.approx(479.5, abs=5)
