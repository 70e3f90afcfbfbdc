"""Camera-to-table calibration from one image of a ChArUco board lying flat on the table.

The board gives the camera's pose; the intrinsics (K, dist) come from a JSON file or from
several views of the board (estimate_intrinsics). The result is a `Calibration` in world
coordinates whose table plane is the board's surface.

Board convention (what `board_origin_world` means): OpenCV's board frame has its origin at the
outer top-left corner of the printed pattern (as `board_image` draws it), x to the right, y
*down* the printed page, z into the page. ChArUco corner 0 is the inner chessboard corner one
square right and one square down from that origin, an X-junction you can put a ruler on, so it
is the point we place in the world: `board_origin_world` = world position of corner 0. The
board lies face up with its x axis along world +x and the printed page's top edge towards world
+y; the page's "down" is then world −y and its z (into the page) is world −z. With the
simulated cell's top camera (image right = +x, image up = +y) the board appears the right way
up. A board turned by 180° still gives a pose, but a wrong one: check the corner ids drawn on
`board_image` against the table before calibrating.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from flatcell.calibration import Calibration

# Board frame (OpenCV) → world axes: x stays, y and z flip (a rotation: det = +1).
BOARD_TO_WORLD = np.diag([1.0, -1.0, -1.0])


class CalibrationError(ValueError):
    """The image cannot calibrate the camera; the message says why."""


class BoardNotFound(CalibrationError):
    """No marker of the board was found in the image."""


class TooFewCorners(CalibrationError):
    """The board was seen, but not enough of its corners for a pose."""


@dataclass(frozen=True)
class CharucoBoard:
    """A ChArUco board: squares_x × squares_y squares, ArUco markers in the white ones."""

    squares_x: int = 9
    squares_y: int = 7  # odd: unaffected by OpenCV 4.6's change for even row counts
    square_m: float = 0.04
    marker_m: float = 0.03
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False  # boards from OpenCV < 4.6 or calib.io with even rows

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise ValueError("a ChArUco board needs at least 2×2 squares")
        if not 0 < self.marker_m < self.square_m:
            raise ValueError("the marker must be smaller than the square")
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}")

    @property
    def size_m(self) -> tuple[float, float]:
        """(width, height) of the squares pattern in metres."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def cv_board(self) -> cv2.aruco.CharucoBoard:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m,
                                       self.marker_m, dictionary)
        board.setLegacyPattern(self.legacy_pattern)
        return board

    def board_to_world(self, origin: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) with world = A @ board + b, for corner 0 at `origin` (see the module doc)."""
        corner0 = np.array([self.square_m, self.square_m, 0.0])
        return BOARD_TO_WORLD, np.asarray(origin, dtype=float) - BOARD_TO_WORLD @ corner0


@dataclass(frozen=True)
class TableCalibration:
    calibration: Calibration  # world frame; table_z: the board's surface unless told
    reprojection_px: float  # RMS over the corners used
    corners: int


def board_image(spec: CharucoBoard, px_per_square: int = 100,
                margin_px: int | None = None) -> np.ndarray:
    """The board as a grey uint8 image to print or texture: exactly px_per_square per square,
    a white margin (default half a square) around it."""
    margin = px_per_square // 2 if margin_px is None else margin_px
    size = (spec.squares_x * px_per_square + 2 * margin,
            spec.squares_y * px_per_square + 2 * margin)
    return spec.cv_board().generateImage(size, marginSize=margin, borderBits=1)


def _grey(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise CalibrationError(f"expected a uint8 image, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return cv2.cvtColor(image[:, :, :3], cv2.COLOR_RGB2GRAY)
    raise CalibrationError(f"expected an H×W or H×W×3 image, got shape {image.shape}")


def detect_corners(image: np.ndarray, spec: CharucoBoard,
                   min_corners: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(object points (N, 3) in the board frame, image points (N, 2)) of the ChArUco corners.

    Raises BoardNotFound or TooFewCorners (also when the corners seen lie on one line).
    """
    board = spec.cv_board()
    corners, ids, _, marker_ids = cv2.aruco.CharucoDetector(board).detectBoard(_grey(image))
    if marker_ids is None or len(marker_ids) == 0:
        raise BoardNotFound(f"no {spec.dictionary} marker of the board in the image")
    n = 0 if ids is None else len(ids)
    if n < max(4, min_corners):
        hint = (" (an even row count? try the legacy pattern)" if n == 0 and len(marker_ids) > 1
                else "")
        raise TooFewCorners(f"{len(marker_ids)} markers but only {n} ChArUco corners seen, "
                            f"need {max(4, min_corners)}{hint}")
    if board.checkCharucoCornersCollinear(ids):
        raise TooFewCorners(f"the {n} ChArUco corners seen lie on one line")
    # The stubs want a sequence of marker corners; a ChArUco board takes its (N, 1, 2) array.
    obj, img = board.matchImagePoints(corners, ids)  # type: ignore[call-overload]
    return obj.reshape(-1, 3).astype(float), img.reshape(-1, 2).astype(float)


def _undistort(points: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Image points → where the pinhole K (no distortion) puts them: the undistorted image."""
    if dist is None or not np.any(dist):
        return points
    return cv2.undistortPoints(points.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)


def calibrate_table(image: np.ndarray, spec: CharucoBoard, K: np.ndarray,
                    dist: np.ndarray | None = None, *,
                    board_origin_world: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    table_z: float | None = None, min_corners: int = 6) -> TableCalibration:
    """The camera's calibration in world coordinates from one image of the board on the table.

    `image` is the raw frame (RGB or grey); corners are undistorted with (K, dist) before the
    pose is solved, so the result describes the image cv2.undistort(frame, K, dist) — what
    OpenCVCamera hands out when given the same K and dist. `table_z` is the plane the cell
    presses on (the pads' and cloth's table), by default the board's surface; give the table's
    own z when the board is a thick plate.
    """
    K = np.asarray(K, dtype=float).reshape(3, 3)
    dist_arr = None if dist is None else np.asarray(dist, dtype=float).reshape(-1)
    grey = _grey(image)
    obj, img = detect_corners(grey, spec, min_corners)
    img = _undistort(img, K, dist_arr)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("solvePnP found no board pose")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    projected, _ = cv2.projectPoints(obj, rvec, tvec, K, None)
    rms = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - img) ** 2, axis=1))))
    R_board, _ = cv2.Rodrigues(rvec)  # board → camera
    A, b = spec.board_to_world(board_origin_world)  # board → world
    # camera = R_board @ board + tvec, board = A.T @ (world − b)
    R = R_board @ A.T
    t = tvec.reshape(3) - R @ b
    h, w = grey.shape
    meta: dict[str, Any] = {"reprojection_px": rms, "corners": len(obj),
                            "board": asdict(spec),
                            "board_origin_world": [float(v) for v in board_origin_world]}
    plane = float(board_origin_world[2]) if table_z is None else float(table_z)
    cal = Calibration(K=K, R=R, t=t, width=w, height=h, table_z=plane, metadata=meta)
    return TableCalibration(calibration=cal, reprojection_px=rms, corners=len(obj))


# ---- intrinsics -------------------------------------------------------------------------
@dataclass(frozen=True)
class Intrinsics:
    K: np.ndarray
    dist: np.ndarray
    rms_px: float = float("nan")  # cv2.calibrateCamera's RMS, when estimated
    views: int = 0

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps({"K": self.K.tolist(), "dist": self.dist.tolist(),
                                    "rms_px": self.rms_px, "views": self.views}, indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Intrinsics:
        """A JSON object with K (3×3) and dist (any of OpenCV's 4, 5, 8, 12 or 14 terms)."""
        try:
            data = json.loads(Path(path).read_text())
            K = np.asarray(data["K"], dtype=float)
            dist = np.asarray(data.get("dist", []), dtype=float).reshape(-1)
        except OSError as exc:
            raise ValueError(f"cannot read intrinsics {path}: {exc.strerror}") from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} is not an intrinsics file (JSON with K, dist): "
                             f"{exc}") from None
        if K.shape != (3, 3) or dist.size not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"{path}: K must be 3×3 and dist have 0/4/5/8/12/14 terms")
        return cls(K=K, dist=dist if dist.size else np.zeros(5))


def estimate_intrinsics(images: list[np.ndarray], spec: CharucoBoard,
                        min_corners: int = 12) -> Intrinsics:
    """K and dist (k1 k2 p1 p2 k3) from several views of the board at different tilts.

    Views where the board is not found are skipped; a fronto-parallel set cannot fix the focal
    length, so tilt the board (±20–40°) between views.
    """
    objs, imgs, size = [], [], None
    for image in images:
        grey = _grey(image)
        size = size or grey.shape[::-1]
        if grey.shape[::-1] != size:
            raise CalibrationError("the views differ in size")
        try:
            obj, img = detect_corners(grey, spec, min_corners)
        except CalibrationError:
            continue
        objs.append(obj.astype(np.float32))
        imgs.append(img.astype(np.float32))
    if len(objs) < 3:
        raise CalibrationError(f"the board was found in {len(objs)} of {len(images)} views, "
                               "need at least 3")
    assert size is not None  # set by the first view
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, size, None, None)
    return Intrinsics(K=K, dist=dist.reshape(-1), rms_px=float(rms), views=len(objs))
