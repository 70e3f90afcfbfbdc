"""Shared by the real-cell tests: the cloth's corners, table-plane errors, a lens distortion."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from flatcell.calibration import Calibration
from real.charuco import CharucoBoard
from sim.fabrics import CLOTH_SIDE_M

HALF = CLOTH_SIDE_M / 2
CLOTH_CORNERS = np.array([[-HALF, -HALF, 0.0], [HALF, -HALF, 0.0], [HALF, HALF, 0.0],
                          [-HALF, HALF, 0.0]])
# A moderate barrel distortion, as a cheap wide lens has (k1 k2 p1 p2 k3).
DIST = np.array([-0.12, 0.05, 0.0008, -0.0005, 0.0])


def cloth_corner_errors_m(true: Calibration, recovered: Calibration) -> np.ndarray:
    """Each flat-cloth corner's pixel under the true calibration, taken back to the table
    (z = 0, where the cloth lies) by the recovered one: the distance to the true corner."""
    px = true.world_to_pixel(CLOTH_CORNERS)
    back = dataclasses.replace(recovered, table_z=0.0).pixel_to_table(px)
    return np.linalg.norm(back - CLOTH_CORNERS, axis=1)


def board_corners_world(spec: CharucoBoard, origin: tuple[float, float, float]) -> np.ndarray:
    A, b = spec.board_to_world(origin)
    return spec.cv_board().getChessboardCorners() @ A.T + b


def distort(image: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """What a lens with (K, dist) would record of the pinhole image `image` (same K)."""
    h, w = image.shape[:2]
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(grid.astype(np.float64), K, dist, P=K).reshape(h, w, 2)
    return cv2.remap(image, ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR)
