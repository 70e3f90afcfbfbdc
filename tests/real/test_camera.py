"""OpenCVCamera on real video files and image sequences of simulated renders: the cell image
it hands out and the calibration it maps agree, through undistortion, crop and resize."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flatcell.calibration import Calibration
from real.camera import CameraError, OpenCVCamera
from real.charuco import CharucoBoard, detect_corners
from sim.charuco import BoardView, render_board
from tests.real.helpers import DIST, distort

COARSE = CharucoBoard(7, 5, 0.06, 0.045, "DICT_4X4_50")
CROP = (64, 32, 384, 384)


@pytest.fixture(scope="module")
def view() -> BoardView:
    v = render_board(COARSE, size=512)
    v.image[40:60, 70:90] = (255, 0, 0)  # a red patch (RGB) inside the crop, off the board
    return v


def write_video(path: Path, frames: list[np.ndarray], fourcc: str) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 10, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def corner_error_px(image: np.ndarray, cal: Calibration, origin: tuple[float, float, float]
                    ) -> float:
    """Detected board corners vs. where the calibration projects the true ones (px)."""
    obj, img = detect_corners(image, COARSE)
    A, b = COARSE.board_to_world(origin)
    return float(np.abs(cal.world_to_pixel(obj @ A.T + b) - img).max())


@pytest.mark.parametrize("name,fourcc", [("cell.avi", "MJPG"), ("cell.mp4", "mp4v")])
def test_video_file_through_crop_and_resize(tmp_path: Path, view: BoardView, name: str,
                                            fourcc: str) -> None:
    path = write_video(tmp_path / name, [view.image] * 3, fourcc)
    with OpenCVCamera(str(path), crop=CROP, size=256) as cam:
        cal = cam.calibration_for(view.calibration)
        assert (cal.width, cal.height) == (256, 256)
        for _ in range(3):
            image = cam.grab()
            assert image.shape == (256, 256, 3) and image.dtype == np.uint8
        red = image[(50 - 32) * 2 // 3, (80 - 64) * 2 // 3]
        assert red[0] > 180 and red[2] < 80, "the camera hands out RGB"
        assert corner_error_px(image, cal, view.origin) < 0.5
        with pytest.raises(CameraError, match="no frame"):
            cam.grab()


def test_undistortion_matches_the_calibration(tmp_path: Path, view: BoardView) -> None:
    K, dist = view.calibration.K, 4 * DIST  # strong enough to move the board's corners
    path = write_video(tmp_path / "lens.avi", [distort(view.image, K, dist)] * 2, "MJPG")
    with OpenCVCamera(str(path), crop=CROP, size=256, K=K, dist=dist) as cam:
        fixed = cam.grab()
        cal = cam.calibration_for(view.calibration)
    with OpenCVCamera(str(path), crop=CROP, size=256) as cam:
        raw = cam.grab()
    fixed_px = corner_error_px(fixed, cal, view.origin)
    raw_px = corner_error_px(raw, cal, view.origin)
    assert fixed_px < 0.5 and raw_px > 3 * fixed_px, (fixed_px, raw_px)


def test_a_live_image_sequence_gives_the_newest_frame(tmp_path: Path, view: BoardView) -> None:
    """A sequence is a camera that writes frames as it takes them: a grab is the newest one,
    the same one again when none came since, and a frame written after opening is found
    (given two frames at open: with one, OpenCV 5.1 treats the sequence as a single still)."""
    folder = tmp_path / "frames"
    folder.mkdir()
    bgr = cv2.cvtColor(view.image, cv2.COLOR_RGB2BGR)
    cv2.imwrite(str(folder / "000000.png"), bgr // 4)
    cv2.imwrite(str(folder / "000001.png"), bgr)
    with OpenCVCamera(str(folder / "%06d.png"), crop=CROP) as cam:
        first = cam.grab()
        assert np.array_equal(cam.grab(), first)
        cv2.imwrite(str(folder / "000002.png"), bgr // 3)
        cv2.imwrite(str(folder / "000003.png"), bgr // 2)
        late = cam.grab()
    def expected(img: np.ndarray) -> np.ndarray:
        return cv2.resize(img[32:416, 64:448], (256, 256), interpolation=cv2.INTER_AREA)
    assert np.array_equal(first, expected(view.image))  # PNG is lossless: exactly the pipeline's
    assert np.array_equal(late, expected(view.image // 2))


def test_an_empty_image_sequence_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="cannot open"):
        OpenCVCamera(str(tmp_path / "none" / "%06d.png"))


def test_clear_errors(tmp_path: Path, view: BoardView) -> None:
    with pytest.raises(CameraError, match="cannot open"):
        OpenCVCamera(str(tmp_path / "missing.mp4"))
    path = write_video(tmp_path / "one.avi", [view.image], "MJPG")
    with pytest.raises(CameraError, match="exposure"):
        OpenCVCamera(str(path), exposure=100)
    with OpenCVCamera(str(path), crop=(400, 0, 200, 200)) as cam, \
            pytest.raises(CameraError, match="does not fit"):
        cam.grab()
    with pytest.raises(ValueError, match="both K and dist"):
        OpenCVCamera(str(path), K=np.eye(3))
