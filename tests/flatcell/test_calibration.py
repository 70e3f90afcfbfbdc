"""Pixel ↔ table-plane round trips, for a top-down and for an oblique camera."""

from __future__ import annotations

import numpy as np
import pytest

from flatcell.calibration import Calibration, OffTable


def top_down() -> Calibration:
    return Calibration.from_mujoco_camera(np.array([0.0, 0.0, 1.2]), np.eye(3), 32.5, 256, 256)


def test_top_down_axes_and_scale() -> None:
    cal = top_down()
    centre = cal.world_to_pixel(np.array([0.0, 0.0, 0.0]))[0]
    assert centre == pytest.approx([127.5, 127.5])
    right, up = cal.world_to_pixel(np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]]))
    assert right[0] > centre[0] and right[1] == pytest.approx(centre[1])  # +x is image right
    assert up[1] < centre[1]  # +y is image up
    gsd = 2 * 1.2 * np.tan(np.radians(32.5 / 2)) / 256
    assert cal.metres_per_pixel_at_table() == pytest.approx(gsd, rel=1e-9)


@pytest.mark.parametrize("tilt_deg", [0.0, 12.0])
def test_round_trip_under_half_a_pixel(tilt_deg: float) -> None:
    a = np.radians(tilt_deg)
    xmat = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    cal = Calibration.from_mujoco_camera(np.array([0.0, -0.2, 1.2]), xmat, 40.0, 256, 256)
    rng = np.random.default_rng(0)
    px = rng.uniform(0, 255, size=(500, 2))
    world = cal.pixel_to_table(px)
    assert np.allclose(world[:, 2], 0.0)
    assert np.abs(cal.world_to_pixel(world) - px).max() < 0.5e-6
    pts = np.column_stack([rng.uniform(-0.2, 0.2, (100, 2)), np.zeros(100)])
    assert np.abs(cal.pixel_to_table(cal.world_to_pixel(pts)) - pts).max() < 1e-9


def test_rays_that_miss_the_table() -> None:
    cal = Calibration.from_mujoco_camera(np.array([0.0, 0.0, 1.2]), np.eye(3), 32.5, 256, 256,
                                         table_z=2.0)
    with pytest.raises(OffTable):
        cal.pixel_to_table(np.array([[10.0, 10.0]]))


def oblique() -> Calibration:
    a = np.radians(12.0)
    xmat = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    return Calibration.from_mujoco_camera(np.array([0.02, -0.2, 1.2]), xmat, 40.0, 640, 480,
                                          table_z=0.004)


def test_json_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    cal = oblique()
    cal = Calibration(cal.K, cal.R, cal.t, cal.width, cal.height, cal.table_z,
                      metadata={"reprojection_px": 0.12, "corners": 40})
    back = Calibration.load(cal.save(tmp_path / "cal.json"))
    for name in ("K", "R", "t"):
        assert np.array_equal(getattr(back, name), getattr(cal, name))
    assert (back.width, back.height, back.table_z) == (640, 480, 0.004)
    assert back.metadata == {"reprojection_px": 0.12, "corners": 40}
    assert Calibration.from_dict(top_down().to_dict()).to_dict() == top_down().to_dict()
    assert "metadata" not in top_down().to_dict()


def test_bad_json_is_a_value_error(tmp_path) -> None:  # type: ignore[no-untyped-def]
    d = top_down().to_dict()
    with pytest.raises(ValueError, match="missing 'R'"):
        Calibration.from_dict({k: v for k, v in d.items() if k != "R"})
    with pytest.raises(ValueError, match="not a rotation"):
        Calibration.from_dict({**d, "R": (2 * np.eye(3)).tolist()})
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        Calibration.load(tmp_path / "x.json")


def blob_centre(image: np.ndarray) -> np.ndarray:
    """The intensity-weighted centre of an image, in pixel-centre coordinates."""
    v, u = np.indices(image.shape)
    w = image.astype(float)
    return np.array([(u * w).sum(), (v * w).sum()]) / w.sum()


@pytest.mark.parametrize("crop,size", [((64, 16, 512, 448), (256, 224)),
                                       ((100, 0, 480, 480), (256, 256))])
def test_cropped_resized_follows_cv2(crop: tuple[int, int, int, int],
                                     size: tuple[int, int]) -> None:
    """A spot drawn where a world point projects lands, after cv2 crop + resize (INTER_AREA),
    where the derived calibration projects the same point."""
    cv2 = pytest.importorskip("cv2")
    cal = oblique()
    x0, y0, w, h = crop
    derived = cal.cropped(*crop).resized(*size)
    assert (derived.width, derived.height) == size
    for point in ([0.03, -0.05, 0.004], [-0.1, 0.02, 0.004]):
        u, v = cal.world_to_pixel(np.array(point))[0]
        vv, uu = np.indices((cal.height, cal.width))
        spot = np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * 4.0**2))
        moved = cv2.resize(spot[y0:y0 + h, x0:x0 + w], size, interpolation=cv2.INTER_AREA)
        expected = derived.world_to_pixel(np.array(point))[0]
        assert np.abs(blob_centre(moved) - expected).max() < 0.02
        # and back: the derived pixel still meets the table at the same point
        assert np.abs(derived.pixel_to_table(expected[None])[0] - point).max() < 1e-9


def test_resize_keeps_the_centre_convention() -> None:
    cal = top_down()
    half = cal.resized(128, 128)
    assert half.K[0, 2] == pytest.approx(63.5) and half.K[0, 0] == pytest.approx(cal.K[0, 0] / 2)
    with pytest.raises(ValueError, match="does not fit"):
        cal.cropped(200, 0, 100, 100)
