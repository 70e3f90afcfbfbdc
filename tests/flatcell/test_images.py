"""Decoding uploads: formats accepted, damaged and oversized files refused with the reason."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image as PILImage

from flatcell.errors import InvalidInput, TooLarge
from flatcell.images import decode_upload, normalise
from flatcell.synth import synth_fabric
from tests.helpers import encode

LIMITS = dict(max_bytes=5_000_000, max_pixels=10_000_000, min_side=32)
RGB = synth_fabric(4).image


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp"])
def test_accepted_formats_decode(ext: str) -> None:
    d = decode_upload(encode(RGB, ext), **LIMITS)
    assert d.rgb.shape == (256, 256, 3)
    assert d.ext == {".png": "png", ".jpg": "jpg", ".bmp": "bmp"}[ext]
    if ext != ".jpg":
        assert np.array_equal(d.rgb, RGB)


def test_same_bytes_same_hash() -> None:
    data = encode(RGB, ".png")
    assert decode_upload(data, **LIMITS).sha256 == decode_upload(bytes(data), **LIMITS).sha256


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"", "empty"),
        (b"name,coverage\nshirt,0.8\n", "not an image"),
        (encode(RGB, ".png")[:3000], "damaged or truncated"),
    ],
)
def test_bad_files_are_refused(data: bytes, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        decode_upload(data, **LIMITS)


def test_other_formats_are_refused() -> None:
    buf = io.BytesIO()
    PILImage.fromarray(RGB).save(buf, format="GIF")
    with pytest.raises(InvalidInput, match="GIF images are not accepted"):
        decode_upload(buf.getvalue(), **LIMITS)


def test_limits() -> None:
    with pytest.raises(TooLarge, match="upload limit"):
        decode_upload(encode(RGB, ".bmp"), max_bytes=10_000, max_pixels=10**7, min_side=32)
    with pytest.raises(TooLarge, match="pixel limit"):
        decode_upload(encode(RGB, ".png"), max_bytes=10**7, max_pixels=10_000, min_side=32)
    with pytest.raises(InvalidInput, match="too small"):
        decode_upload(encode(RGB[:20, :20], ".png"), **LIMITS)


def test_normalise_crops_the_centre_square_then_resizes() -> None:
    wide = np.zeros((100, 300, 3), np.uint8)
    wide[:, 100:200] = 255  # the centre square is all white
    out = normalise(wide, 64)
    assert out.shape == (64, 64, 3) and out.min() == 255
