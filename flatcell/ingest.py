"""Ingest: bytes → validated working image → mask, coverage, candidates → one image row."""

from __future__ import annotations

import hashlib
import io
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TypeVar

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.config import Settings
from flatcell.db.models import Candidate, FabricType, Image, Side
from flatcell.db.session import Database
from flatcell.errors import Conflict, InvalidInput
from flatcell.images import atomic_write, decode_upload, encode_png, file_sha256, normalise
from flatcell.perception import Perception, PerceptionSettings, perceive
from flatcell.storage import Store
from flatcell.vision.background import BackgroundModel
from flatcell.vision.segment import NoFabricError

T = TypeVar("T")


def analyse(rgb: np.ndarray, settings: Settings, *, name: str = "image",
            full_area_px: float | None = None,
            background: BackgroundModel | None = None) -> Perception:
    """The same vision pipeline for uploads, imports and rendered observations (perception's,
    with its confidence check against ``full_area_px``, by default the configured flat area)."""
    try:
        seen = perceive(rgb, full_area_px=full_area_px or settings.full_area_px,
                        settings=PerceptionSettings.of(settings), background=background)
    except NoFabricError as exc:
        raise InvalidInput(f"{name}: {exc}") from None
    for side, pts in (("left", seen.candidates.left), ("right", seen.candidates.right)):
        if len(pts) == 0:
            raise InvalidInput(
                f"{name}: the fabric region gives no {side} candidates at a "
                f"{settings.candidate_spacing_px}-px grid; it is too small or too narrow"
            )
    return seen


@dataclass(frozen=True)
class Prepared:
    """An image validated and analysed, nothing stored yet: what its row and files will hold."""

    name: str
    source: bytes | IO[bytes]  # the original, as uploaded
    sha256: str
    ext: str
    working_png: bytes
    width: int  # of the working image
    height: int
    area_px: int
    centroid: tuple[float, float]
    left: np.ndarray
    right: np.ndarray
    # False for a render (`prepare_render`): its PNG is the working image, stored once (there
    # is no other original to keep).
    keep_original: bool = True
    outline: list | None = None  # the fabric mask's outline (flatcell.perception.outline)
    refusal: str | None = None  # why perception would not act on it (the confidence check)
    appearance: dict | None = None  # a simulated render's (sim/appearance.py)


def prepare(source: bytes | IO[bytes], settings: Settings, *, name: str = "upload") -> Prepared:
    """Decode (bounded: see flatcell.decode), normalise and analyse; no side effects."""
    decoded = decode_upload(source, max_bytes=settings.max_upload_bytes,
                            max_pixels=settings.max_image_pixels,
                            min_side=settings.min_image_side, name=name,
                            size=settings.image_size, max_decode_bytes=settings.max_decode_bytes)
    rgb = normalise(decoded.rgb, settings.image_size)
    result = analyse(rgb, settings, name=name)
    seg = result.segmentation
    return Prepared(name=name, source=source, sha256=decoded.sha256, ext=decoded.ext,
                    working_png=encode_png(rgb), width=rgb.shape[1], height=rgb.shape[0],
                    area_px=seg.area_px, centroid=seg.centroid,
                    left=result.candidates.left, right=result.candidates.right,
                    outline=result.outline, refusal=result.refusal)


def prepare_render(rgb: np.ndarray, settings: Settings, *, name: str = "render",
                   full_area_px: float | None = None, background: BackgroundModel | None = None,
                   appearance: dict | None = None) -> Prepared:
    """A rendered (or captured) RGB frame, as `prepare` takes its PNG but without the PNG's
    round trip: normalised, analysed and PNG-encoded once. Its working PNG is the image (its
    SHA-256 the row's; for a frame already at the working size, the PNG `prepare` would have
    been given), stored once. No side effects: a caller in a write transaction prepares first.
    ``background``, ``full_area_px`` and ``appearance``: the observation's (a varied render).
    """
    rgb = normalise(rgb, settings.image_size)
    result = analyse(rgb, settings, name=name, full_area_px=full_area_px, background=background)
    seg = result.segmentation
    png = encode_png(rgb)
    return Prepared(name=name, source=png, sha256=hashlib.sha256(png).hexdigest(), ext="png",
                    working_png=png, width=rgb.shape[1], height=rgb.shape[0],
                    area_px=seg.area_px, centroid=seg.centroid,
                    left=result.candidates.left, right=result.candidates.right,
                    keep_original=False, outline=result.outline, refusal=result.refusal,
                    appearance=appearance)


def store_files(store: Store, p: Prepared) -> list[Path]:
    """Write a prepared image's files (a render's one PNG; an upload's original and working
    image); returns those this call created (content-addressed: others may be there already)."""
    if p.keep_original:
        return store.put(p.sha256, p.source, p.ext, p.working_png)
    return [path] if atomic_write(path := store.image_path(p.sha256), p.working_png) else []


@contextmanager
def files_first(store: Store, p: Prepared) -> Iterator[None]:
    """Store a prepared image's files before the transaction that adds its row (no write lock
    held while writing them), and remove those this call created if the block fails:

        with files_first(store, prepared), db.session(write=True) as s:
            ingest(s, store, prepared, settings, source=...)
    """
    created = store_files(store, p)
    try:
        yield
    except BaseException:
        store.remove(created)
        raise


def fabric_id(session: Session, fabric_code: str | None) -> int | None:
    if fabric_code is None:
        return None
    found = session.scalar(select(FabricType.id).where(FabricType.code == fabric_code))
    if found is None:
        raise InvalidInput(f"unknown fabric type {fabric_code!r}; use I, II, III or IV")
    return found


def _by_sha(session: Session, sha256: str) -> Image | None:
    return session.scalar(select(Image).where(Image.sha256 == sha256))


def _insert(session: Session, p: Prepared, *, source: str, fabric: int | None,
            full: int) -> tuple[Image, bool]:
    image = Image(
        sha256=p.sha256, source=source, original_name=p.name[:255], fabric_type_id=fabric,
        width=p.width, height=p.height, mask_area_px=p.area_px,
        full_area_px=full, coverage=min(1.0, p.area_px / float(full)),  # see Segmentation
        centroid_x=p.centroid[0], centroid_y=p.centroid[1],
        outline=p.outline, refusal=p.refusal, appearance=p.appearance,
    )
    image.candidates = [
        Candidate(x=int(x), y=int(y), side=side)
        for side, pts in ((Side.left, p.left), (Side.right, p.right))
        for x, y in pts
    ]
    try:
        with session.begin_nested():
            session.add(image)
            session.flush()
    except IntegrityError:
        # A concurrent upload of the same bytes won the race: theirs is ours.
        winner = _by_sha(session, p.sha256)
        if winner is None:
            raise
        return winner, False
    return image, True


def ingest(
    session: Session,
    store: Store,
    data: bytes | IO[bytes] | Prepared,
    settings: Settings,
    *,
    source: str,
    name: str = "upload",
    fabric_code: str | None = None,
    full_area_px: int | None = None,
) -> tuple[Image, bool]:
    """Add one image; returns (row, created). The same bytes twice give the same row.

    ``full_area_px`` overrides the configured flat area, e.g. with the simulated camera's.
    The files are written before the row; if the row is not added they are removed again.
    ``data`` already `prepare`d keeps the decoding and segmenting out of ``session``: a caller
    in a write transaction should prepare first (on SQLite it holds the one write lock).
    """
    fabric = fabric_id(session, fabric_code)
    if isinstance(data, Prepared):
        sha = data.sha256
    else:
        sha = file_sha256(io.BytesIO(data) if isinstance(data, bytes) else data)
    existing = _by_sha(session, sha)
    if existing is not None:
        return existing, False
    prepared = data if isinstance(data, Prepared) else prepare(data, settings, name=name)
    created = store_files(store, prepared)  # none when `files_first` stored them
    try:
        return _insert(session, prepared, source=source, fabric=fabric,
                       full=full_area_px or settings.full_area_px)
    except BaseException:
        store.remove(created)
        raise


def ingest_batch(
    db: Database,
    store: Store,
    files: Sequence[tuple[str, IO[bytes]]],
    settings: Settings,
    present: Callable[[Image, bool], T],
    *,
    source: str,
    fabric_code: str | None = None,
) -> list[T]:
    """Add every file or none, rows and files alike; returns ``present(row, created)`` of each.

    Every file is decoded and analysed before anything is written (an error names the file);
    then the new files are stored and the rows added in one transaction. If that fails, the
    files this batch created are removed again (those already there stay: other rows use them).
    """
    plan: list[tuple[str, Prepared | None]] = []  # (sha256, what to add; None: already there)
    with db.session() as session:
        fabric = fabric_id(session, fabric_code)
        seen: set[str] = set()
        for name, fp in files:
            sha = file_sha256(fp)
            if sha in seen or _by_sha(session, sha) is not None:
                plan.append((sha, None))
            else:
                plan.append((sha, prepare(fp, settings, name=name)))
            seen.add(sha)
    created: list[Path] = []
    try:
        for _, p in plan:
            if p is not None:
                created += store_files(store, p)
        with db.session(write=True) as session:
            rows: dict[str, Image] = {}
            out = []
            for sha, p in plan:
                if p is None:
                    image = rows.get(sha) or _by_sha(session, sha)
                    if image is None:
                        raise Conflict("an image of this batch was deleted while it was being "
                                       "uploaded; send the batch again")
                    new = False
                else:
                    image, new = _insert(session, p, source=source, fabric=fabric,
                                         full=settings.full_area_px)
                rows[sha] = image
                out.append(present(image, new))
    except BaseException:
        store.remove(created)
        raise
    return out
