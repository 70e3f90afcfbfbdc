"""Ingest: one row per distinct upload, candidates stored, nothing written on refusal."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import Candidate, Image, Side
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.images import read_png
from flatcell.ingest import ingest
from flatcell.storage import Store
from tests.helpers import encode, fabric_png


def count(db: Database, model: type) -> int:
    with db.session() as s:
        return s.scalar(select(func.count()).select_from(model)) or 0


def test_ingest_stores_image_mask_stats_and_candidates(
    db: Database, store: Store, settings: Settings
) -> None:
    data = fabric_png(1)
    with db.session(write=True) as s:
        image, created = ingest(s, store, data, settings, source="upload", name="a.png")
        assert created
        image_id, sha = image.id, image.sha256
        sides = [c.side for c in image.candidates]
    assert sides.count(Side.left) > 10 and sides.count(Side.right) > 10
    assert np.array_equal(read_png(store.image_path(sha)), read_png_bytes(data))
    with db.session() as s:
        row = s.get(Image, image_id)
        assert row is not None
        assert row.coverage == pytest.approx(row.mask_area_px / settings.full_area_px)
        for c in row.candidates:  # left of the band, right of it
            if c.side == Side.left:
                assert c.x < row.centroid_x
            else:
                assert c.x > row.centroid_x


def read_png_bytes(data: bytes) -> np.ndarray:
    import cv2

    return cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR),
                        cv2.COLOR_BGR2RGB)


def test_same_bytes_same_image(db: Database, store: Store, settings: Settings) -> None:
    data = fabric_png(2)
    with db.session(write=True) as s:
        first, _ = ingest(s, store, data, settings, source="upload")
    with db.session(write=True) as s:
        again, created = ingest(s, store, data, settings, source="import")
    assert not created and again.id == first.id
    assert count(db, Image) == 1


def test_large_images_are_resized_to_working_resolution(
    db: Database, store: Store, settings: Settings
) -> None:
    import cv2

    from flatcell.synth import synth_fabric

    big = cv2.resize(synth_fabric(5).image, (1024, 1024), interpolation=cv2.INTER_NEAREST)
    with db.session(write=True) as s:
        image, _ = ingest(s, store, encode(big, ".jpg"), settings, source="upload")
        assert (image.width, image.height) == (256, 256)


def test_no_fabric_writes_nothing(db: Database, store: Store, settings: Settings) -> None:
    black = encode(np.zeros((256, 256, 3), np.uint8), ".png")
    with pytest.raises(InvalidInput, match="no fabric found"), db.session(write=True) as s:
        ingest(s, store, black, settings, source="upload", name="black.png")
    assert count(db, Image) == 0 and count(db, Candidate) == 0
    assert not store.images.exists() or not any(store.images.rglob("*.png"))


def test_unknown_fabric_type(db: Database, store: Store, settings: Settings) -> None:
    with (pytest.raises(InvalidInput, match="unknown fabric type 'V'"),
          db.session(write=True) as s):
        ingest(s, store, fabric_png(3), settings, source="upload", fabric_code="V")


def test_a_mask_larger_than_the_flat_fabric_is_full_coverage_not_more(
    db: Database, store: Store, settings: Settings
) -> None:
    """An upload from another camera than the flat area was measured for: coverage is capped
    at 1 (what a reward can use); the raw mask area stays beside the flat area."""
    rgb = np.zeros((256, 256, 3), np.uint8)
    rgb[28:228, 28:228] = 235  # 40,000 px of fabric, the flat area says 16,384
    small_flat = settings.model_copy(update={"full_area_px": 16384})
    with db.session(write=True) as s:
        image, _ = ingest(s, store, encode(rgb, ".png"), small_flat, source="upload")
        assert image.mask_area_px > image.full_area_px == 16384
        assert image.coverage == 1.0


def test_a_render_is_prepared_as_its_png_would_be_and_stored_once(
    db: Database, store: Store, settings: Settings
) -> None:
    """`prepare_render` (the generate job's): the row and the working image `prepare` gives the
    render's PNG, without the PNG's decode and second encode; one file, no separate original."""
    from flatcell.images import encode_png
    from flatcell.ingest import files_first, prepare, prepare_render
    from flatcell.synth import synth_fabric

    rgb = synth_fabric(7).image
    render, via_png = prepare_render(rgb, settings), prepare(encode_png(rgb), settings)
    assert render.sha256 == via_png.sha256 and render.working_png == via_png.working_png
    assert (render.area_px, render.centroid) == (via_png.area_px, via_png.centroid)
    assert np.array_equal(render.left, via_png.left)
    assert np.array_equal(render.right, via_png.right)
    with files_first(store, render), db.session(write=True) as s:
        image, created = ingest(s, store, render, settings, source="sim")
        assert created and image.sha256 == render.sha256
    assert store.image_path(render.sha256).read_bytes() == render.working_png
    assert not store.originals.exists() or not any(store.originals.rglob("*"))

    # A transaction that fails after the files were stored takes this call's files with it.
    other = prepare_render(synth_fabric(8).image, settings)
    with pytest.raises(RuntimeError, match="later"), files_first(store, other), \
            db.session(write=True) as s:
        ingest(s, store, other, settings, source="sim")
        raise RuntimeError("something later in the transaction")
    assert not store.image_path(other.sha256).exists()
    assert store.image_path(render.sha256).exists() and count(db, Image) == 1
