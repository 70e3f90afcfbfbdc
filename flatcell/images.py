"""Images in: validate and decode uploads, normalise to the working resolution, store by hash."""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image as PILImage, UnidentifiedImageError

from flatcell.errors import InvalidInput, TooLarge

FORMATS = {"PNG": "png", "JPEG": "jpg", "BMP": "bmp"}


@dataclass(frozen=True)
class Decoded:
    rgb: np.ndarray  # H×W×3 uint8, as uploaded
    sha256: str
    ext: str


def decode_upload(
    data: bytes, *, max_bytes: int, max_pixels: int, min_side: int, name: str = "upload"
) -> Decoded:
    """Decode PNG/JPEG/BMP bytes fully; refuse anything else, truncated or oversized."""
    if len(data) > max_bytes:
        raise TooLarge(f"{name}: {len(data)} bytes is over the {max_bytes}-byte upload limit")
    if not data:
        raise InvalidInput(f"{name}: the file is empty")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", PILImage.DecompressionBombWarning)
            img = PILImage.open(io.BytesIO(data))
            fmt = img.format
            if fmt not in FORMATS:
                raise InvalidInput(f"{name}: {fmt} images are not accepted; send PNG, JPEG or BMP")
            w, h = img.size
            if w * h > max_pixels:
                raise TooLarge(f"{name}: {w}×{h} pixels is over the {max_pixels}-pixel limit")
            img.load()  # full decode: a truncated file fails here
            rgb = np.asarray(img.convert("RGB"))
    except UnidentifiedImageError:
        raise InvalidInput(f"{name}: not an image (send PNG, JPEG or BMP)") from None
    except (OSError, SyntaxError, ValueError, PILImage.DecompressionBombWarning,
            PILImage.DecompressionBombError) as exc:
        if isinstance(exc, InvalidInput | TooLarge):
            raise
        raise InvalidInput(f"{name}: the image data is damaged or truncated ({exc})") from None
    if min(w, h) < min_side:
        raise InvalidInput(
            f"{name}: {w}×{h} is too small; each side must be at least {min_side} px")
    return Decoded(rgb=rgb, sha256=hashlib.sha256(data).hexdigest(), ext=FORMATS[fmt])


def normalise(rgb: np.ndarray, size: int) -> np.ndarray:
    """Centre-crop to a square, then resize to size×size (area interpolation when shrinking)."""
    h, w = rgb.shape[:2]
    side = min(h, w)
    y0, x0 = (h - side) // 2, (w - side) // 2
    square = rgb[y0 : y0 + side, x0 : x0 + side]
    if side == size:
        return np.ascontiguousarray(square)
    interp = cv2.INTER_AREA if side > size else cv2.INTER_LINEAR
    return cv2.resize(square, (size, size), interpolation=interp)


def encode_png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def read_png(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(path)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def atomic_write(path: Path, data: bytes) -> None:
    """Write through a temporary file and rename, so a reader never sees half a file."""
    if path.exists():
        return  # content-addressed: the same name always holds the same bytes
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
