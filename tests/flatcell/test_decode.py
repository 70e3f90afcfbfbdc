"""Bounded decoding: the header is checked before any pixel, PNGs decode strip by strip to
exactly what a whole-image decoder gives, and the reduced decode matches the full one."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from PIL import Image as PILImage

import flatcell.decode as decode_module
from flatcell.errors import InvalidInput, TooLarge
from flatcell.images import decode_upload, normalise
from flatcell.synth import synth_fabric
from tests.helpers import encode
from tests.memory import MIB, peak, reset_peak, rss
from tests.pngs import big_fabric_png, bomb_png, write_png

LIMITS = dict(max_bytes=50_000_000, max_pixels=40_000_000, min_side=8)
RNG = np.random.default_rng(7)
H, W = 45, 61  # odd sizes: partial Adam7 blocks, partial reduction boxes
RGB8 = RNG.integers(0, 256, (H, W, 3))


def opencv_rgb(data: bytes) -> np.ndarray:
    """The reference: OpenCV's (libpng's) whole-image decode to 8-bit RGB."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def cases() -> dict[str, bytes]:
    grey = RNG.integers(0, 256, (H, W))
    pal = RNG.integers(0, 256, (16, 3))
    out = {}
    for interlace in (False, True):
        tag = "adam7" if interlace else "plain"
        out |= {
            f"rgb8-{tag}": write_png(RGB8, ctype=2, depth=8, interlace=interlace),
            f"rgba8-{tag}": write_png(np.dstack([RGB8, grey]), ctype=6, depth=8,
                                      interlace=interlace),
            f"rgb16-{tag}": write_png(RGB8 * 257 + 5, ctype=2, depth=16, interlace=interlace),
            f"rgba16-{tag}": write_png(np.dstack([RGB8, grey]) * 256, ctype=6, depth=16,
                                       interlace=interlace),
            f"grey8-{tag}": write_png(grey, ctype=0, depth=8, interlace=interlace),
            f"greya8-{tag}": write_png(np.dstack([grey, grey // 2]), ctype=4, depth=8,
                                       interlace=interlace),
            f"grey16-{tag}": write_png(grey * 256 + 3, ctype=0, depth=16, interlace=interlace),
            f"grey1-{tag}": write_png(grey % 2, ctype=0, depth=1, interlace=interlace),
            f"grey2-{tag}": write_png(grey % 4, ctype=0, depth=2, interlace=interlace),
            f"grey4-{tag}": write_png(grey % 16, ctype=0, depth=4, interlace=interlace),
            f"pal4-{tag}": write_png(grey % 16, ctype=3, depth=4, palette=pal,
                                     interlace=interlace),
            f"pal8-{tag}": write_png(grey % 16, ctype=3, depth=8, palette=pal,
                                     interlace=interlace),
        }
    return out


CASES = cases()


@pytest.mark.parametrize("strip_bytes", [2 * 1024 * 1024, 100, 1])
@pytest.mark.parametrize("kind", sorted(CASES))
def test_png_strips_decode_exactly(kind: str, strip_bytes: int,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """Every colour type and depth, interlaced or not, in one strip or in many (down to one
    scanline a strip): the same pixels as libpng's whole-image decode."""
    monkeypatch.setattr(decode_module, "STRIP_BYTES", strip_bytes)
    data = CASES[kind]
    d = decode_upload(data, **LIMITS)
    assert (d.width, d.height) == (W, H)
    assert np.array_equal(d.rgb, opencv_rgb(data))


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp"])
def test_reduced_decode_matches_the_full_one(ext: str) -> None:
    """With a working size the decode keeps only the centre square, reduced on the way:
    normalised, it is the full decode normalised, to within rounding (JPEG: its own scaling)."""
    wide = cv2.resize(synth_fabric(3).image, (1500, 1100), interpolation=cv2.INTER_LINEAR)
    data = encode(wide, ext)
    full = normalise(decode_upload(data, **LIMITS).rgb, 256)
    reduced = decode_upload(data, **LIMITS, size=256)
    assert (reduced.width, reduced.height) == (1500, 1100)
    assert 256 <= reduced.rgb.shape[0] < 512 and reduced.rgb.shape[0] == reduced.rgb.shape[1]
    diff = np.abs(normalise(reduced.rgb, 256).astype(int) - full.astype(int))
    assert diff.mean() < (2.0 if ext == ".jpg" else 0.6) and np.percentile(diff, 99) < 12


def test_a_bomb_is_refused_by_its_header_with_the_limit() -> None:
    data = bomb_png(20000, 20000)
    assert len(data) < 1000
    with pytest.raises(TooLarge, match=r"20000×20000 pixels is over the 40000000-pixel limit"):
        decode_upload(data, **LIMITS, size=256)


def test_a_jpeg_bomb_is_refused_by_its_header() -> None:
    # A JPEG's SOF says 30000×30000; Pillow's own check would call it a decompression bomb.
    img = PILImage.new("L", (16, 16))
    buf = io.BytesIO()
    img.save(buf, "JPEG")
    data = bytearray(buf.getvalue())
    sof = data.index(b"\xff\xc0")
    data[sof + 5: sof + 9] = (30000).to_bytes(2, "big") * 2
    with pytest.raises(TooLarge, match="30000×30000 pixels is over the 40000000-pixel limit"):
        decode_upload(bytes(data), **LIMITS, size=256)


def test_big_png_decodes_in_bounded_memory() -> None:
    """39 Mpx, 8-bit RGB (117 MB of pixels): the decode adds far less than that to the peak."""
    data = big_fabric_png(6250, 6250)
    idle = rss()
    reset_peak()
    d = decode_upload(data, **LIMITS, size=256)
    grown = peak() - idle
    assert d.rgb.shape == (261, 261, 3)  # 6250 // 256 = 24 pixels a box, the last one partial
    assert d.rgb[130, 130].tolist() == [255, 255, 255] and d.rgb[0, 0].tolist() == [0, 0, 0]
    assert grown < 50 * MIB, f"the peak grew by {grown // MIB} MiB"


def test_a_progressive_jpeg_over_the_decode_budget_is_413() -> None:
    """libjpeg keeps all of a progressive file's coefficients whatever the scale: refused by
    its estimate, with the limit named."""
    img = PILImage.new("RGB", (3000, 3000), (200, 30, 30))
    buf = io.BytesIO()
    img.save(buf, "JPEG", progressive=True, subsampling=0)
    with pytest.raises(TooLarge, match="progressive 3000×3000 JPEG needs about 52 MiB"):
        decode_upload(buf.getvalue(), **LIMITS, size=256, max_decode_bytes=32 * 1024 * 1024)
    ok = decode_upload(buf.getvalue(), **LIMITS, size=256)  # the default 64 MiB
    assert ok.rgb[0, 0].tolist() == pytest.approx([200, 30, 30], abs=3)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (CASES["rgb8-plain"][:-40], "damaged or truncated"),  # the last rows are missing
        (CASES["rgb8-plain"][:33], "damaged or truncated"),  # the header alone
        (CASES["rgb8-plain"][:19] + b"\x3c" + CASES["rgb8-plain"][20:], "checksum"),  # width
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 40, "damaged or truncated"),
    ],
)
def test_broken_pngs_are_422(data: bytes, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        decode_upload(data, **LIMITS, size=256)
