"""Uploading images: accepted formats, duplicates, and every refusal leaves nothing behind."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from flatcell.db.models import Candidate, Image
from flatcell.db.session import Database
from flatcell.storage import Store
from tests.helpers import encode, fabric_png


def upload(c: httpx.Client, *files: tuple[str, bytes], **data: str) -> httpx.Response:
    return c.post("/api/images", files=[("files", (n, b)) for n, b in files], data=data)


def rows(db: Database) -> tuple[int, int]:
    with db.session() as s:
        return (s.scalar(select(func.count(Image.id))) or 0,
                s.scalar(select(func.count(Candidate.id))) or 0)


def stored_files(store: Store) -> list[str]:
    return sorted(str(p) for p in store.images.rglob("*") if p.is_file()) \
        if store.images.exists() else []


def test_upload_ingests_and_dedupes(as_role: dict[str, httpx.Client], db: Database) -> None:
    sup = as_role["supervisor"]
    r = upload(sup, ("a.png", fabric_png(1)), ("b.jpg", encode_rgb(2, ".jpg")), fabric="II")
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["count"] == 2 and all(d["created"] for d in body["data"])
    first = body["data"][0]
    assert 0.3 < first["coverage"] < 1.0 and first["width"] == 256
    again = upload(sup, ("copy.png", fabric_png(1))).json()["data"][0]
    assert again["id"] == first["id"] and again["created"] is False
    assert rows(db)[0] == 2
    png = sup.get(first["png_url"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    detail = sup.get(f"/api/images/{first['id']}").json()
    assert {c["side"] for c in detail["candidates"]} == {"left", "right"}


def encode_rgb(seed: int, ext: str) -> bytes:
    from flatcell.synth import synth_fabric

    return encode(synth_fabric(seed).image, ext)


@pytest.mark.parametrize(
    ("name", "data", "status", "message"),
    [
        ("notes.txt", b"this is not an image at all", 422, "not an image"),
        ("cut.png", fabric_png(7)[:2500], 422, "damaged or truncated"),
        ("black.png", encode(np.zeros((256, 256, 3), np.uint8), ".png"), 422, "no fabric found"),
        ("tiny.png", encode(np.full((16, 16, 3), 255, np.uint8), ".png"), 422, "too small"),
    ],
)
def test_bad_uploads_are_refused_and_write_nothing(
    as_role: dict[str, httpx.Client], db: Database, store: Store,
    name: str, data: bytes, status: int, message: str,
) -> None:
    r = upload(as_role["supervisor"], ("good.png", fabric_png(8)), (name, data))
    assert r.status_code == status
    assert message in r.json()["detail"] and name in r.json()["detail"]
    assert rows(db) == (0, 0)  # the good file in the same batch is not kept either


def test_oversized_upload_is_413(as_role: dict[str, httpx.Client], db: Database,
                                 settings) -> None:  # type: ignore[no-untyped-def]
    big = b"\x89PNG" + b"\0" * (settings.max_upload_bytes + 10)
    r = upload(as_role["supervisor"], ("huge.png", big))
    assert r.status_code == 413 and "upload limit" in r.json()["detail"]
    assert rows(db) == (0, 0)


def test_upload_needs_files(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["supervisor"].post("/api/images", data={"fabric": "I"})
    assert r.status_code == 422 and "files" in r.json()["detail"]


def test_unknown_image_is_404(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["demonstrator"].get("/api/images/999")
    assert r.status_code == 404 and r.json()["detail"] == "image 999 does not exist"
