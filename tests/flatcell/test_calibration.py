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
