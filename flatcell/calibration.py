"""Camera calibration: pixel ↔ point on the table plane, both ways (ray–plane intersection).

Pinhole model in OpenCV's convention: K (intrinsics), R and t (world → camera), camera z
forward, image y down. Pixel coordinates are continuous with pixel index i centred at i, so
the integer candidate coordinates are pixel centres. A real camera's calibration (from
cv2.calibrateCamera and a hand–eye step) drops in as the same object.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class OffTable(ValueError):
    """The ray through this pixel does not meet the table plane in front of the camera."""


@dataclass(frozen=True)
class Calibration:
    K: np.ndarray  # 3×3 intrinsics
    R: np.ndarray  # 3×3 rotation, world → camera
    t: np.ndarray  # (3,) translation, world → camera
    width: int
    height: int
    table_z: float = 0.0  # the table plane z = table_z in world coordinates

    @classmethod
    def from_mujoco_camera(cls, pos: np.ndarray, xmat: np.ndarray, fovy_deg: float,
                           width: int, height: int, table_z: float = 0.0) -> Calibration:
        """From a MuJoCo camera pose (its frame looks down −z with y up) and vertical FOV."""
        f = (height / 2.0) / np.tan(np.radians(fovy_deg) / 2.0)
        K = np.array([[f, 0.0, width / 2.0 - 0.5], [0.0, f, height / 2.0 - 0.5], [0, 0, 1.0]])
        cam_to_world_mj = np.asarray(xmat, dtype=float).reshape(3, 3)
        flip = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera axes → OpenCV camera axes
        R = flip @ cam_to_world_mj.T
        t = -R @ np.asarray(pos, dtype=float)
        return cls(K=K, R=R, t=t, width=width, height=height, table_z=table_z)

    @property
    def center(self) -> np.ndarray:
        """The camera centre in world coordinates."""
        return -self.R.T @ self.t

    def world_to_pixel(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points → (N, 2) pixel coordinates (u right, v down)."""
        p = np.atleast_2d(points) @ self.R.T + self.t
        if np.any(p[:, 2] <= 0):
            raise ValueError("a point is behind the camera")
        uv = p @ self.K.T
        return uv[:, :2] / uv[:, 2:3]

    def pixel_to_table(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels → (N, 3) points where their rays meet the plane z = table_z."""
        uv1 = np.column_stack([np.atleast_2d(pixels), np.ones(len(np.atleast_2d(pixels)))])
        rays = (uv1 @ np.linalg.inv(self.K).T) @ self.R  # directions in world coordinates
        c = self.center
        dz = rays[:, 2]
        if np.any(np.abs(dz) < 1e-12):
            raise OffTable("a pixel's ray runs parallel to the table")
        s = (self.table_z - c[2]) / dz
        if np.any(s <= 0):
            raise OffTable("a pixel's ray meets the table plane behind the camera")
        return c + s[:, None] * rays

    def metres_per_pixel_at_table(self) -> float:
        """Ground sampling distance at the image centre."""
        a, b = self.pixel_to_table(np.array([[self.width / 2.0, self.height / 2.0],
                                             [self.width / 2.0 + 1.0, self.height / 2.0]]))
        return float(np.linalg.norm(b - a))
