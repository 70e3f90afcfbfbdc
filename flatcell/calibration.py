"""Camera calibration: pixel ↔ point on the table plane, both ways (ray–plane intersection).

Pinhole model in OpenCV's convention: K (intrinsics), R and t (world → camera), camera z
forward, image y down. Pixel coordinates are continuous with pixel index i centred at i, so
the integer candidate coordinates are pixel centres. A real camera's calibration (from
cv2.calibrateCamera and a ChArUco board on the table, see real/charuco.py) drops in as the
same object, and travels as JSON (save/load). Cropping and resizing an image change its
calibration in closed form (cropped/resized), so a camera's full-frame calibration maps to the
cell's 256×256 image.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    # Where it came from (e.g. reprojection_px, the board, the crop); JSON-able, kept as is by
    # cropped/resized since it describes how the source calibration was measured.
    metadata: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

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

    # ---- image operations ---------------------------------------------------------------
    def cropped(self, x0: int, y0: int, w: int, h: int) -> Calibration:
        """The calibration of image[y0:y0+h, x0:x0+w]: the principal point shifts."""
        if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > self.width or y0 + h > self.height:
            raise ValueError(f"crop {x0},{y0},{w},{h} does not fit a {self.width}×{self.height} "
                             "image")
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        return self._with_intrinsics(shift @ self.K, w, h)

    def resized(self, width: int, height: int) -> Calibration:
        """The calibration of cv2.resize(image, (width, height)).

        cv2.resize maps pixel centres with u' = (u + 0.5)·s − 0.5 (s = new size / old size),
        for INTER_AREA and INTER_LINEAR alike.
        """
        if width <= 0 or height <= 0:
            raise ValueError(f"cannot resize to {width}×{height}")
        sx, sy = width / self.width, height / self.height
        scale = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
        return self._with_intrinsics(scale @ self.K, width, height)

    def _with_intrinsics(self, K: np.ndarray, width: int, height: int) -> Calibration:
        return Calibration(K=K, R=self.R.copy(), t=self.t.copy(), width=int(width),
                           height=int(height), table_z=self.table_z, metadata=dict(self.metadata))

    # ---- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain lists and numbers, ready for json.dumps."""
        out: dict[str, Any] = {
            "K": np.asarray(self.K, dtype=float).tolist(),
            "R": np.asarray(self.R, dtype=float).tolist(),
            "t": np.asarray(self.t, dtype=float).reshape(3).tolist(),
            "width": int(self.width), "height": int(self.height), "table_z": float(self.table_z),
        }
        if self.metadata:
            out["metadata"] = dict(self.metadata)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Calibration:
        """The inverse of to_dict; a missing or malformed field is a ValueError naming it."""
        try:
            K = np.asarray(d["K"], dtype=float)
            R = np.asarray(d["R"], dtype=float)
            t = np.asarray(d["t"], dtype=float).reshape(-1)
            width, height = int(d["width"]), int(d["height"])
            table_z = float(d.get("table_z", 0.0))
        except KeyError as exc:
            raise ValueError(f"calibration is missing {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"calibration has a malformed field: {exc}") from None
        for name, a, shape in (("K", K, (3, 3)), ("R", R, (3, 3)), ("t", t, (3,))):
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"calibration {name} must be finite with shape {shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise ValueError("calibration R is not a rotation")
        return cls(K=K, R=R, t=t, width=width, height=height, table_z=table_z,
                   metadata=dict(d.get("metadata") or {}))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a file written by save; a file that is not JSON is a ValueError."""
        try:
            data = json.loads(Path(path).read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path} is not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError(f"{path} does not hold a calibration object")
        return cls.from_dict(data)
