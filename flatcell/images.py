"""Images in: validate and decode uploads, normalise to the working resolution, store by hash."""

from __future__ import annotations

import hashlib
import io
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import cv2
import numpy as np
from PIL import Image as PILImage, UnidentifiedImageError

from flatcell.decode import Damaged, decode, read_header, sniff
from flatcell.errors import InvalidInput, TooLarge

FORMATS = {"PNG": "png", "JPEG": "jpg", "BMP": "bmp"}  # accepted formats, their extension


MIB = 1024 * 1024


@dataclass(frozen=True)
class Decoded:
    rgb: np.ndarray  # H×W×3 uint8: the whole image, or with ``size``, its centre square reduced
    sha256: str
    ext: str
    width: int  # of the image as uploaded
    height: int


def decode_upload(
    source: bytes | IO[bytes], *, max_bytes: int, max_pixels: int, min_side: int,
    name: str = "upload", size: int | None = None, max_decode_bytes: int = 64 * MIB,
) -> Decoded:
    """Validate and decode PNG/JPEG/BMP bytes or a seekable file; refuse anything else.

    The header is read first: the pixel limit and the minimum side are checked before a pixel
    is decoded. With ``size`` only the centre square is kept, box-averaged while decoding to
    between ``size`` and 2·``size`` a side (``normalise`` finishes it), so the memory a decode
    takes stays bounded (see flatcell.decode) whatever the image.
    """
    fp: IO[bytes] = io.BytesIO(source) if isinstance(source, bytes | bytearray) else source
    length = fp.seek(0, os.SEEK_END)
    if length > max_bytes:
        raise TooLarge(f"{name}: {length} bytes is over the {max_bytes}-byte upload limit")
    if not length:
        raise InvalidInput(f"{name}: the file is empty")
    fmt = sniff(fp)
    if fmt is None:
        raise InvalidInput(_not_accepted(fp, name))
    try:
        header = read_header(fp, fmt)
    except Damaged as exc:
        raise InvalidInput(f"{name}: the image data is damaged or truncated ({exc})") from None
    w, h = header.width, header.height
    if w * h > max_pixels:
        raise TooLarge(f"{name}: {w}×{h} pixels is over the {max_pixels}-pixel limit")
    if min(w, h) < min_side:
        raise InvalidInput(
            f"{name}: {w}×{h} is too small; each side must be at least {min_side} px")
    if size is None:
        box, factor = (0, 0, w, h), 1
    else:
        side = min(w, h)
        box, factor = ((w - side) // 2, (h - side) // 2, side, side), max(1, side // size)
    try:
        rgb = decode(fp, header, box=box, factor=factor, budget=max_decode_bytes, name=name)
    except Damaged as exc:
        raise InvalidInput(f"{name}: the image data is damaged or truncated ({exc})") from None
    return Decoded(rgb=rgb, sha256=file_sha256(fp), ext=FORMATS[fmt], width=w, height=h)


def _not_accepted(fp: IO[bytes], name: str) -> str:
    """Name the format of a file we do not take, if Pillow knows it."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fp.seek(0)
            fmt = PILImage.open(fp).format
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError,
            PILImage.DecompressionBombError):
        fmt = None
    if fmt:
        return f"{name}: {fmt} images are not accepted; send PNG, JPEG or BMP"
    return f"{name}: not an image (send PNG, JPEG or BMP)"


def file_sha256(fp: IO[bytes]) -> str:
    digest = hashlib.sha256()
    fp.seek(0)
    while chunk := fp.read(MIB):
        digest.update(chunk)
    fp.seek(0)
    return digest.hexdigest()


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


def atomic_write(path: Path, data: bytes | IO[bytes]) -> bool:
    """Write through a temporary file and rename, so a reader never sees half a file.

    ``data`` is bytes or a file to copy from its start. Returns whether the file was created:
    content-addressed, an existing one already holds the same bytes and is left as it is.
    """
    if path.exists():
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            if isinstance(data, bytes | bytearray):
                f.write(data)
            else:
                data.seek(0)
                shutil.copyfileobj(data, f, MIB)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return True
