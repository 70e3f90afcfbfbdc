"""Bounded-memory image decoding: the header first, then only as many pixels as the work needs.

An upload's pixel count is read from its header before anything is decoded, so a decompression
bomb is refused by its size. What is decoded is box-averaged on the fly into a small canvas (the
centre square, reduced by an integer factor), so the peak memory of a decode does not grow with
the image:

- **PNG** is inflated in strips of scanlines; each strip is handed to OpenCV as a small PNG of its
  own, led by the previous strip's last (already unfiltered) row, so libpng does the unfiltering
  and no more than a strip is ever held. Interlaced (Adam7) files go pass by pass the same way.
- **JPEG** uses libjpeg's scaled decoding (Pillow's ``draft``: 1/2, 1/4 or 1/8 of each side).
  A progressive JPEG keeps every DCT coefficient until the end whatever the scale, so its cost
  is estimated from the header and refused past the decode budget.
- **BMP** is decoded in its own mode (one byte a pixel for palette and grey files) and converted
  band by band.

Each format's cost is estimated from the header and refused past ``budget`` bytes (413).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO

import cv2
import numpy as np
from PIL import BmpImagePlugin, Image as PILImage, JpegImagePlugin

from flatcell.errors import TooLarge

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
STRIP_BYTES = 2 * 1024 * 1024  # PNG scanline bytes decoded at a time
# Adam7: (x0, y0, dx, dy) of each pass.
ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
         (0, 1, 1, 2))
# Bytes per pixel → an 8/16-bit layout with the same filter stride whose decoded samples are the
# raw bytes themselves: (colour type, bit depth, width = "pixels" or "bytes").
IDENTITY = {1: (0, 8), 2: (0, 16), 3: (2, 8), 4: (6, 8), 6: (2, 16), 8: (6, 16)}
CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}


class Damaged(Exception):
    """The data is not a well-formed image of the format its header names."""


@dataclass(frozen=True)
class Header:
    fmt: str  # "PNG", "JPEG" or "BMP"
    width: int
    height: int


def sniff(fp: IO[bytes]) -> str | None:
    fp.seek(0)
    head = fp.read(8)
    fp.seek(0)
    if head.startswith(PNG_SIGNATURE):
        return "PNG"
    if head.startswith(b"\xff\xd8\xff"):
        return "JPEG"
    if head.startswith(b"BM"):
        return "BMP"
    return None


def read_header(fp: IO[bytes], fmt: str) -> Header:
    """The image's size from its header alone (nothing is decoded); Damaged if unreadable."""
    fp.seek(0)
    if fmt == "PNG":
        ihdr = _png_ihdr(fp)
        return Header(fmt, ihdr.width, ihdr.height)
    try:
        img = _pillow_open(fp, fmt)
    except (OSError, SyntaxError, ValueError, IndexError, TypeError, struct.error) as exc:
        raise Damaged(str(exc)) from None
    return Header(fmt, *img.size)


def _pillow_open(fp: IO[bytes], fmt: str) -> PILImage.Image:
    # The format's own class, not Image.open: open() also runs Pillow's decompression-bomb check,
    # whose error would hide the size (our caller refuses big images with their size instead).
    fp.seek(0)
    cls = JpegImagePlugin.JpegImageFile if fmt == "JPEG" else BmpImagePlugin.BmpImageFile
    return cls(fp)


def decode(fp: IO[bytes], header: Header, *, box: tuple[int, int, int, int], factor: int,
           budget: int, name: str) -> np.ndarray:
    """The pixels of ``box`` (x0, y0, width, height), RGB uint8, reduced by about ``factor``.

    Raises TooLarge when the decode would need more than ``budget`` bytes, Damaged when the data
    is broken.
    """
    fp.seek(0)
    try:
        if header.fmt == "PNG":
            canvas = Canvas(*box, factor)
            _decode_png(fp, canvas, budget=budget, name=name)
        elif header.fmt == "JPEG":
            canvas = _decode_jpeg(fp, header, box, factor, budget=budget, name=name)
        else:
            canvas = _decode_bmp(fp, header, box, factor, budget=budget, name=name)
    except (OSError, SyntaxError, ValueError, IndexError, TypeError, struct.error,
            zlib.error) as exc:
        raise Damaged(str(exc)) from None
    return canvas.result()


def _over_budget(name: str, what: str, need: int, budget: int) -> TooLarge:
    mib = 1024 * 1024
    return TooLarge(f"{name}: {what} needs about {-(-need // mib)} MiB to decode, over the "
                    f"{budget // mib} MiB decode limit (FLATCELL_MAX_DECODE_BYTES)")


class Canvas:
    """Accumulates pixels of a box (x0, y0, w, h) of the image, averaged over factor² blocks."""

    def __init__(self, x0: int, y0: int, w: int, h: int, factor: int) -> None:
        self.x0, self.y0, self.w, self.h, self.f = x0, y0, w, h, factor
        self.rows, self.cols = -(-h // factor), -(-w // factor)
        if factor == 1:
            self.out = np.zeros((h, w, 3), np.uint8)
            self.seen = np.zeros(h, bool)
        else:
            self.sum = np.zeros((self.rows, self.cols, 3), np.float32)
            self.count = np.zeros((self.rows, self.cols), np.float32)

    def add(self, rgb: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> None:
        """Pixels rgb[i, j] of image row ys[i], column xs[j] (both increasing)."""
        r0, r1 = np.searchsorted(ys, (self.y0, self.y0 + self.h))
        c0, c1 = np.searchsorted(xs, (self.x0, self.x0 + self.w))
        if r0 == r1 or c0 == c1:
            return
        rgb = rgb[r0:r1, c0:c1]  # a view: the rows and columns inside the box
        ry, cx = ys[r0:r1] - self.y0, xs[c0:c1] - self.x0
        if self.f == 1:
            self.out[np.ix_(ry, cx)] = rgb
            self.seen[ry] = True
            return
        by, bx = ry // self.f, cx // self.f
        starts_y = np.flatnonzero(np.r_[True, by[1:] != by[:-1]])
        starts_x = np.flatnonzero(np.r_[True, bx[1:] != bx[:-1]])
        block = np.add.reduceat(rgb, starts_y, axis=0, dtype=np.uint32)
        block = np.add.reduceat(block, starts_x, axis=1)
        ny = np.diff(np.r_[starts_y, len(by)])
        nx = np.diff(np.r_[starts_x, len(bx)])
        cells = np.ix_(by[starts_y], bx[starts_x])
        self.sum[cells] += block
        self.count[cells] += np.outer(ny, nx)

    def result(self) -> np.ndarray:
        if self.f == 1:
            if not self.seen.all():
                raise Damaged("the image data ends before the last row")
            return self.out
        if (self.count == 0).any():
            raise Damaged("the image data ends before the last row")
        return np.rint(self.sum / self.count[..., None]).astype(np.uint8)


# ---- PNG ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Ihdr:
    width: int
    height: int
    depth: int
    ctype: int
    interlace: int

    @property
    def bpp(self) -> int:
        """Bytes per pixel for the filters (at least 1)."""
        return max(1, CHANNELS[self.ctype] * self.depth // 8)

    def row_bytes(self, width: int) -> int:
        return (width * CHANNELS[self.ctype] * self.depth + 7) // 8


def _read_exact(fp: IO[bytes], n: int) -> bytes:
    data = fp.read(n)
    if len(data) != n:
        raise Damaged("the file ends early")
    return data


def _png_ihdr(fp: IO[bytes]) -> Ihdr:
    fp.seek(0)
    if _read_exact(fp, 8) != PNG_SIGNATURE:
        raise Damaged("no PNG signature")
    length, ctype = struct.unpack(">I4s", _read_exact(fp, 8))
    if ctype != b"IHDR" or length != 13:
        raise Damaged("the first chunk is not IHDR")
    data = _read_exact(fp, 13)
    (crc,) = struct.unpack(">I", _read_exact(fp, 4))
    if zlib.crc32(data, zlib.crc32(b"IHDR")) != crc:
        raise Damaged("IHDR checksum mismatch")
    w, h, depth, colour, compression, filt, interlace = struct.unpack(">IIBBBBB", data)
    if (w == 0 or h == 0 or colour not in DEPTHS or depth not in DEPTHS[colour]
            or compression != 0 or filt != 0 or interlace not in (0, 1)):
        raise Damaged("invalid IHDR")
    return Ihdr(w, h, depth, colour, interlace)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return (struct.pack(">I", len(data)) + kind + data
            + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind))))


class _Inflater:
    """The IDAT stream of a PNG, inflated on demand, never more than asked for."""

    def __init__(self, fp: IO[bytes], first_idat_len: int) -> None:
        self.fp = fp
        self.remaining = first_idat_len  # bytes left in the current IDAT chunk
        self.crc = zlib.crc32(b"IDAT")
        self.done = False
        self.z = zlib.decompressobj()
        self.buf = bytearray()
        self.tail = b""

    def _next_input(self) -> bytes:
        while self.remaining == 0:
            if self.done:
                return b""
            (crc,) = struct.unpack(">I", _read_exact(self.fp, 4))
            if crc != self.crc:
                raise Damaged("IDAT checksum mismatch")
            length, kind = struct.unpack(">I4s", _read_exact(self.fp, 8))
            if kind != b"IDAT":
                self.done = True  # the image data is over
                return b""
            if length > 0x7FFFFFFF:
                raise Damaged("chunk length out of range")
            self.remaining, self.crc = length, zlib.crc32(b"IDAT")
        piece = _read_exact(self.fp, min(self.remaining, 1 << 20))
        self.remaining -= len(piece)
        self.crc = zlib.crc32(piece, self.crc)
        return piece

    def read(self, n: int) -> bytes:
        while len(self.buf) < n:
            data = self.tail or self._next_input()
            if not data:
                raise Damaged("the image data ends early")
            self.buf += self.z.decompress(data, max(n - len(self.buf), 1 << 16))
            self.tail = self.z.unconsumed_tail
            if self.z.eof and len(self.buf) < n:
                raise Damaged("the image data ends early")
        out = bytes(self.buf[:n])
        del self.buf[:n]
        return out


def _png_passes(ihdr: Ihdr) -> Iterator[tuple[int, int, int, int, int, int]]:
    """(x0, y0, dx, dy, width, height) of each non-empty pass."""
    passes = ADAM7 if ihdr.interlace else ((0, 0, 1, 1),)
    for x0, y0, dx, dy in passes:
        pw = (ihdr.width - x0 + dx - 1) // dx if ihdr.width > x0 else 0
        ph = (ihdr.height - y0 + dy - 1) // dy if ihdr.height > y0 else 0
        if pw and ph:
            yield x0, y0, dx, dy, pw, ph


def _decode_png(fp: IO[bytes], canvas: Canvas, *, budget: int, name: str) -> None:
    ihdr = _png_ihdr(fp)
    widest = ihdr.row_bytes(ihdr.width) + 1
    strip = max(1, STRIP_BYTES // widest)
    need = 8 * strip * widest  # the strip, its copies and its pixels, each at most twice
    if need > budget:
        raise _over_budget(name, f"a PNG {ihdr.width} pixels wide", need, budget)
    palette = np.zeros((256, 3), np.uint8)
    while True:  # the chunks before the image data
        length, kind = struct.unpack(">I4s", _read_exact(fp, 8))
        if length > 0x7FFFFFFF:
            raise Damaged("chunk length out of range")
        if kind == b"IDAT":
            break
        if kind == b"IEND":
            raise Damaged("no image data")
        if kind == b"PLTE":
            data = _read_exact(fp, length)
            (crc,) = struct.unpack(">I", _read_exact(fp, 4))
            if zlib.crc32(data, zlib.crc32(kind)) != crc or length % 3 or length > 768:
                raise Damaged("invalid PLTE")
            entries = np.frombuffer(data, np.uint8).reshape(-1, 3)
            palette[: len(entries)] = entries
        else:
            fp.seek(length + 4, 1)  # ancillary (text, colour profile, ...): not needed
    inflater = _Inflater(fp, length)
    for x0, y0, dx, dy, pw, ph in _png_passes(ihdr):
        row_bytes = ihdr.row_bytes(pw)
        rows_per = max(1, STRIP_BYTES // (row_bytes + 1))
        prev: bytes | None = None  # the last unfiltered row of the previous strip
        for first in range(0, ph, rows_per):
            n = min(rows_per, ph - first)
            filtered = inflater.read(n * (row_bytes + 1))
            raw = _unfilter(ihdr, pw, row_bytes, filtered, n, prev)
            prev = raw[-1].tobytes()
            ys = y0 + dy * np.arange(first, first + n)
            xs = x0 + dx * np.arange(pw)
            canvas.add(_to_rgb(ihdr, raw, pw, palette), ys, xs)


def _unfilter(ihdr: Ihdr, pw: int, row_bytes: int, filtered: bytes, n: int,
              prev: bytes | None) -> np.ndarray:
    """libpng unfilters a strip, as a PNG whose samples are the raw bytes: (n, row_bytes) uint8."""
    bpp = ihdr.bpp
    ctype, depth = IDENTITY[bpp]
    width = row_bytes if bpp == 1 else pw
    lead = b"\x00" + prev if prev is not None else b""
    rows = n + (prev is not None)
    png = b"".join((
        PNG_SIGNATURE,
        _chunk(b"IHDR", struct.pack(">IIBBBBB", width, rows, depth, ctype, 0, 0, 0)),
        _chunk(b"IDAT", zlib.compress(lead + filtered, 0)),
        _chunk(b"IEND", b""),
    ))
    px = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    if px is None or px.shape[0] != rows:
        raise Damaged("invalid scanline filter")
    px = px[rows - n:]
    if px.ndim == 3:  # OpenCV gives BGR(A): back to the file's RGB(A) order
        px = px[..., [2, 1, 0, 3] if px.shape[2] == 4 else [2, 1, 0]]
    if px.dtype == np.uint16:
        px = px.astype(">u2")
    return np.ascontiguousarray(px).view(np.uint8).reshape(n, row_bytes)


def _to_rgb(ihdr: Ihdr, raw: np.ndarray, pw: int, palette: np.ndarray) -> np.ndarray:
    """Raw scanline bytes → (n, pw, 3) uint8; 16-bit samples keep their high byte, alpha goes."""
    n = raw.shape[0]
    ch = CHANNELS[ihdr.ctype]
    if ihdr.depth == 16:
        samples = raw[:, 0::2]
    elif ihdr.depth == 8:
        samples = raw
    else:
        d = ihdr.depth
        bits = np.unpackbits(raw, axis=1)[:, : pw * d].reshape(n, pw, d)
        weights = (1 << np.arange(d - 1, -1, -1)).astype(np.uint8)
        samples = (bits * weights).sum(axis=2, dtype=np.uint8)
        if ihdr.ctype == 0:
            samples = samples * np.uint8(255 // ((1 << d) - 1))
    px = samples.reshape(n, pw, ch)
    if ihdr.ctype == 3:
        return palette[px[..., 0]]
    if ch <= 2:  # grey, grey + alpha
        return np.repeat(px[..., :1], 3, axis=2)
    return np.ascontiguousarray(px[..., :3])


# ---- JPEG and BMP ---------------------------------------------------------------------------

def _decode_jpeg(fp: IO[bytes], header: Header, box: tuple[int, int, int, int], factor: int,
                 *, budget: int, name: str) -> Canvas:
    img = _pillow_open(fp, "JPEG")
    assert isinstance(img, JpegImagePlugin.JpegImageFile)
    w, h = header.width, header.height
    if img.info.get("progressive") or img.info.get("progression"):
        # libjpeg keeps every coefficient of a progressive file, 2 bytes a sample, at any scale.
        hmax = max(c[1] for c in img.layer) or 1
        vmax = max(c[2] for c in img.layer) or 1
        need = sum(2 * (-(-w * c[1] // (8 * hmax)) * 8) * (-(-h * c[2] // (8 * vmax)) * 8)
                   for c in img.layer)
        if need > budget:
            raise _over_budget(name, f"a progressive {w}×{h} JPEG", need, budget)
    keep = max(1, min(box[2], box[3]) // factor)  # pixels a side the result keeps
    img.draft("RGB", (keep, keep))  # libjpeg decodes at 1/1, 1/2, 1/4 or 1/8 of each side
    scale = int(img.decoderconfig[0]) if img.decoderconfig else 1
    need = img.size[0] * img.size[1] * 4
    if need > budget:
        raise _over_budget(name, f"a {w}×{h} JPEG", need, budget)
    img.load()
    return _bands(img, _scaled(box, scale, img.size), max(1, factor // scale))


def _scaled(box: tuple[int, int, int, int], scale: int,
            size: tuple[int, int]) -> tuple[int, int, int, int]:
    x0, y0 = box[0] // scale, box[1] // scale
    return (x0, y0, max(1, min(size[0] - x0, box[2] // scale)),
            max(1, min(size[1] - y0, box[3] // scale)))


def _decode_bmp(fp: IO[bytes], header: Header, box: tuple[int, int, int, int], factor: int,
                *, budget: int, name: str) -> Canvas:
    img = _pillow_open(fp, "BMP")
    per_pixel = 1 if img.mode in ("1", "L", "P") else 4
    need = header.width * header.height * per_pixel
    if need > budget:
        raise _over_budget(name, f"a {header.width}×{header.height} BMP", need, budget)
    img.load()
    return _bands(img, box, factor)


def _bands(img: PILImage.Image, box: tuple[int, int, int, int], factor: int) -> Canvas:
    """A decoded Pillow image into a canvas, converted to RGB a band of rows at a time."""
    canvas = Canvas(*box, factor)
    x0, y0, bw, bh = box
    band = max(1, STRIP_BYTES // (4 * bw))
    xs = np.arange(x0, x0 + bw)
    for top in range(y0, y0 + bh, band):
        bottom = min(y0 + bh, top + band)
        rgb = np.asarray(img.crop((x0, top, x0 + bw, bottom)).convert("RGB"))
        canvas.add(rgb, np.arange(top, bottom), xs)
    return canvas
