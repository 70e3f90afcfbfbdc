"""Bounded decoding with libvips: the header is checked before any pixel; every PNG colour type
and depth, interlaced or not, decodes to the right pixels (alpha and tRNS over black, gAMA and
iCCP applied); the reduced decode matches the full one; and the memory a decode takes stays
within its estimate, for every kind of file (measured in a fresh interpreter: docs/decoding.md)."""

from __future__ import annotations

import io
import struct
import zlib

import cv2
import numpy as np
import pytest
import pyvips
from PIL import Image as PILImage

from flatcell.decode import STREAM_ROWS, VIPS_BYTES
from flatcell.errors import InvalidInput, TooLarge
from flatcell.images import decode_upload, normalise
from flatcell.synth import synth_fabric
from tests.helpers import encode
from tests.memory import MIB, decode_peak
from tests.pngs import bomb_png, chunk, fabric_jpeg, repeated_png, write_png

pytestmark = pytest.mark.heavy

LIMITS = dict(max_bytes=50_000_000, max_pixels=40_000_000, min_side=8)
RNG = np.random.default_rng(7)
H, W = 45, 61  # odd sizes: partial Adam7 blocks, partial reduction boxes
KINDS = [(0, 1), (0, 2), (0, 4), (0, 8), (0, 16), (2, 8), (2, 16), (3, 1), (3, 2), (3, 4),
         (3, 8), (4, 8), (4, 16), (6, 8), (6, 16)]  # every (colour type, depth) PNG allows
NAMES = {0: "grey", 2: "rgb", 3: "pal", 4: "greya", 6: "rgba"}


def case(ctype: int, depth: int, interlace: bool) -> tuple[bytes, np.ndarray]:
    """A file and the 8-bit RGB it must decode to, worked out here from its samples: low
    depths scaled to 0–255, 16 bits to their high byte, alpha composited over black."""
    top = (1 << depth) - 1
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}[ctype]
    samples = RNG.integers(0, top + 1, (H, W, channels))
    palette = RNG.integers(0, 256, (1 << depth, 3)) if ctype == 3 else None
    data = write_png(samples, ctype=ctype, depth=depth, interlace=interlace, palette=palette)
    if palette is not None:
        return data, palette[samples[..., 0]].astype(np.uint8)
    colour = samples[..., : 3 if ctype in (2, 6) else 1].astype(np.float64)
    if ctype in (4, 6):
        colour = colour * samples[..., -1:] / top
    want = np.floor(np.rint(colour) / 256) if depth == 16 else np.rint(colour * 255 / top)
    return data, np.broadcast_to(want, (H, W, 3)).astype(np.uint8)


@pytest.mark.parametrize("interlace", [False, True], ids=["plain", "adam7"])
@pytest.mark.parametrize(("ctype", "depth"), KINDS, ids=[f"{NAMES[c]}{d}" for c, d in KINDS])
def test_every_png_kind_decodes_to_its_pixels(ctype: int, depth: int, interlace: bool) -> None:
    data, want = case(ctype, depth, interlace)
    d = decode_upload(data, **LIMITS)
    assert (d.width, d.height) == (W, H) and d.rgb.shape == (H, W, 3)
    diff = np.abs(d.rgb.astype(int) - want)
    assert diff.max() <= (1 if ctype in (4, 6) else 0), f"off by up to {diff.max()}"


def test_trns_makes_those_pixels_transparent() -> None:
    """tRNS: a palette entry's alpha, a grey or RGB key colour; composited over black."""
    idx = np.arange(H * W).reshape(H, W) % 4
    pal = np.array([[200, 100, 50], [10, 20, 30], [255, 255, 255], [0, 128, 255]])
    d = decode_upload(write_png(idx, ctype=3, depth=2, palette=pal,
                                trns=bytes([0, 255, 128])), **LIMITS)
    want = np.array([[0, 0, 0], [10, 20, 30], [128, 128, 128], [0, 128, 255]])
    assert np.abs(d.rgb.astype(int) - want[idx]).max() <= 1

    grey = (np.arange(H * W).reshape(H, W) % 3) * 100  # 0, 100, 200; 100 is the key
    d = decode_upload(write_png(grey, ctype=0, depth=8, trns=struct.pack(">H", 100)), **LIMITS)
    assert np.array_equal(d.rgb[..., 0], np.where(grey == 100, 0, grey))

    rgb = np.dstack([grey, grey // 2, grey // 4]) * 257  # 16-bit, key (100, 50, 25) · 257
    d = decode_upload(write_png(rgb, ctype=2, depth=16,
                                trns=struct.pack(">HHH", *(np.array([100, 50, 25]) * 257))),
                      **LIMITS)
    want_rgb = np.where((grey == 100)[..., None], 0, rgb // 257)
    assert np.array_equal(d.rgb, want_rgb)


def gama(gamma: float) -> bytes:
    return chunk(b"gAMA", struct.pack(">I", round(gamma * 100000)))


def test_gama_is_applied_unless_srgb_or_iccp_says_otherwise() -> None:
    """A linear file (gAMA 1.0): 128 is half the light, shown at 255 · 0.5^(1/2.2) = 186."""
    grey = np.full((H, W), 128)
    linear = decode_upload(write_png(grey, ctype=0, depth=8, colour=(gama(1.0),)), **LIMITS)
    assert np.abs(linear.rgb.astype(int) - 186).max() <= 1
    deep = decode_upload(write_png(grey * 257, ctype=0, depth=16, colour=(gama(1.0),)),
                         **LIMITS)
    assert np.abs(deep.rgb.astype(int) - 186).max() <= 1
    # 1/2.2, the display's own: nothing to do; an sRGB chunk overrides gAMA.
    for colour in ((gama(1 / 2.2),), (gama(1.0), chunk(b"sRGB", b"\x00"))):
        d = decode_upload(write_png(grey, ctype=0, depth=8, colour=colour), **LIMITS)
        assert (d.rgb == 128).all()


def test_an_iccp_profile_is_applied() -> None:
    """Display P3's (234, 51, 34) is sRGB's pure red: with the file's profile applied it
    decodes to (255, 0, 0); read as sRGB it would stay (234, 51, 34)."""
    red = (pyvips.Image.black(1, 1, bands=3) + [255, 0, 0]).cast("uchar").copy(
        interpretation="srgb")
    p3 = red.icc_transform("p3", input_profile="srgb")
    profile = p3.get("icc-profile-data")
    samples = np.broadcast_to(np.array(p3.numpy()).reshape(3), (H, W, 3))
    assert np.abs(samples[0, 0].astype(int) - [234, 51, 34]).max() <= 2
    iccp = chunk(b"iCCP", b"P3\x00\x00" + zlib.compress(profile))
    d = decode_upload(write_png(samples, ctype=2, depth=8, colour=(iccp,)), **LIMITS)
    assert np.abs(d.rgb.astype(int) - [255, 0, 0]).max() <= 2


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


def test_a_progressive_jpeg_over_the_decode_budget_is_413() -> None:
    """libjpeg keeps all of a progressive file's coefficients whatever the scale: refused by
    its estimate, with the limit named."""
    img = PILImage.new("RGB", (3000, 3000), (200, 30, 30))
    buf = io.BytesIO()
    img.save(buf, "JPEG", progressive=True, subsampling=0)
    with pytest.raises(TooLarge, match="progressive 3000×3000 JPEG needs about 56 MiB"):
        decode_upload(buf.getvalue(), **LIMITS, size=256, max_decode_bytes=32 * 1024 * 1024)
    ok = decode_upload(buf.getvalue(), **LIMITS, size=256)  # the default 64 MiB
    assert ok.rgb[0, 0].tolist() == pytest.approx([200, 30, 30], abs=3)


def test_what_cannot_stream_is_refused_by_its_estimate() -> None:
    """An interlaced PNG is decoded whole (RGBA16: 8 bytes a pixel); a very wide one holds its
    rows at full width: both refused before a pixel is decoded, the limit named."""
    data = repeated_png(3000, 3000, ctype=6, depth=16, interlace=True)
    with pytest.raises(TooLarge, match=r"interlaced 3000×3000 PNG needs about 74 MiB .* 64 MiB "
                                       r"decode limit \(FLATCELL_MAX_DECODE_BYTES\)"):
        decode_upload(data, **LIMITS, size=256)
    assert decode_upload(data, **LIMITS, size=256, max_decode_bytes=80 * MIB).rgb.shape[0] >= 256
    with pytest.raises(TooLarge, match="a PNG 400000 pixels wide needs about"):
        decode_upload(repeated_png(400000, 64, ctype=2, depth=8), **LIMITS, size=256)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (write_png(RNG.integers(0, 256, (H, W, 3)), ctype=2, depth=8)[:-40],
         "damaged or truncated"),  # the last rows are missing
        (write_png(RNG.integers(0, 256, (H, W, 3)), ctype=2, depth=8)[:33],
         "damaged or truncated"),  # the header alone
        (bomb_png(64, 64)[:19] + b"\x3c" + bomb_png(64, 64)[20:], "checksum"),  # width
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 40, "damaged or truncated"),
        (bomb_png(64, 64), "damaged or truncated"),  # one row of data for 64
        (fabric_jpeg(400, 400)[:-3000], "damaged or truncated"),
    ],
    ids=["no-last-rows", "header-only", "ihdr-crc", "zeros", "short-data", "jpeg-cut"],
)
def test_broken_files_are_422(data: bytes, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        decode_upload(data, **LIMITS, size=256)


# ---- memory, each in a fresh interpreter (tests.memory.decode_peak) ---------------------------

def estimate(width: int, height: int, pixel_bytes: int, interlace: bool) -> int:
    """What flatcell.decode charges a PNG: the whole image if interlaced, else its window."""
    held = width * height if interlace else min(height, STREAM_ROWS) * width
    return held * pixel_bytes + VIPS_BYTES


def test_the_issue_19_one_bit_png_is_cheap_and_quick() -> None:
    """Issue 19: a 15 kB 6000×6000 1-bit PNG cost +308 MB and 7.7 s (the budget counted packed
    bytes). libvips streams it, one byte a pixel, a window of rows at a time."""
    got = decode_peak("pngs.repeated_png(6000, 6000, ctype=0, depth=1)", **LIMITS, size=256)
    assert got["bytes"] < 20_000 and got.get("shape") == [261, 261, 3], got
    assert got["grown"] < 16 * MIB, f"+{got['grown'] / MIB:.1f} MiB"
    assert got["seconds"] < 3, got
    # Interlaced, it is decoded whole: 36 MB at one byte a pixel, within the 64 MiB budget.
    got = decode_peak("pngs.repeated_png(6000, 6000, ctype=0, depth=1, interlace=True)",
                      **LIMITS, size=256)
    assert got.get("shape") == [261, 261, 3], got
    assert got["grown"] < 36_000_000 + 8 * MIB, f"+{got['grown'] / MIB:.1f} MiB"


@pytest.mark.parametrize("interlace", [False, True], ids=["plain", "adam7"])
@pytest.mark.parametrize(("ctype", "depth"), KINDS, ids=[f"{NAMES[c]}{d}" for c, d in KINDS])
def test_png_memory_stays_within_its_estimate(ctype: int, depth: int, interlace: bool) -> None:
    """16 Mpx of every colour type and depth: the peak stays within what the decode was charged
    (plus 8 MiB of libvips' own) and under the 64 MiB budget; what would not is refused first
    (interlaced files whose whole image is over it), its peak flat."""
    side = 4000
    bands = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}[ctype]
    need = estimate(side, side, bands * (2 if depth == 16 else 1), interlace)
    got = decode_peak(f"pngs.repeated_png({side}, {side}, ctype={ctype}, depth={depth}, "
                      f"interlace={interlace})", **LIMITS, size=256)
    grown = got["grown"]
    print(f"{NAMES[ctype]}{depth} {'adam7' if interlace else 'plain'}: {got['bytes']} bytes, "
          f"+{grown / MIB:.1f} MiB, {got['seconds']:.2f} s, {got.get('shape') or got['error']}")
    if need > 64 * MIB:
        assert got.get("error") == "TooLarge", got
        assert grown < 4 * MIB, f"+{grown / MIB:.1f} MiB"
        return
    assert got.get("shape") == [267, 267, 3], got
    assert grown < min(need + 8 * MIB, 64 * MIB), f"+{grown / MIB:.1f} MiB"


@pytest.mark.parametrize("progressive", [False, True], ids=["baseline", "progressive"])
def test_jpeg_memory_stays_within_its_estimate(progressive: bool) -> None:
    """6000×4000 (24 Mpx, 4:2:0): a baseline JPEG decodes at 1/8 scale in a few MiB; a
    progressive one keeps its coefficients (2 bytes a sample, 72 MB; 74 MiB with the output and
    libvips' own): refused at the default budget, within its estimate at a larger one."""
    make = f"pngs.fabric_jpeg(6000, 4000, progressive={progressive})"
    got = decode_peak(make, **LIMITS, size=256)
    print(f"jpeg progressive={progressive}: +{got['grown'] / MIB:.1f} MiB, "
          f"{got['seconds']:.2f} s, {got.get('shape') or got['message']}")
    if not progressive:
        assert got.get("shape") == [500, 500, 3] and got["grown"] < 16 * MIB, got
        return
    assert got.get("error") == "TooLarge" and "needs about 74 MiB" in got["message"], got
    assert got["grown"] < 4 * MIB
    got = decode_peak(make, **LIMITS, size=256, max_decode_bytes=96 * MIB)
    assert got.get("shape") == [500, 500, 3], got
    assert got["grown"] < 74 * MIB, f"+{got['grown'] / MIB:.1f} MiB"


def test_a_39_megapixel_png_decodes_in_bounded_memory() -> None:
    """6250×6250 8-bit RGB (117 MB of pixels): a window of ~1000 rows, 19 MB."""
    got = decode_peak("pngs.big_fabric_png(6250, 6250)", **LIMITS, size=256)
    assert got.get("shape") == [260, 260, 3], got
    assert got["grown"] < 1024 * 6250 * 3 + 8 * MIB, f"+{got['grown'] / MIB:.1f} MiB"
