"""Ingest: bytes → validated working image → mask, coverage, candidates → one image row."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.config import Settings
from flatcell.db.models import Candidate, FabricType, Image, Side
from flatcell.errors import InvalidInput
from flatcell.images import decode_upload, encode_png, normalise
from flatcell.storage import Store
from flatcell.vision.candidates import CandidateSet, grid_candidates
from flatcell.vision.segment import NoFabricError, Segmentation, segment


@dataclass(frozen=True)
class Analysis:
    segmentation: Segmentation
    candidates: CandidateSet


def analyse(rgb: np.ndarray, settings: Settings, *, name: str = "image") -> Analysis:
    """The same vision pipeline for uploads, imports and (later) rendered observations."""
    try:
        seg = segment(rgb, min_fraction=settings.min_fabric_fraction,
                      min_contrast=settings.min_fabric_contrast)
    except NoFabricError as exc:
        raise InvalidInput(f"{name}: {exc}") from None
    cands = grid_candidates(seg.mask, seg.centroid[0], spacing_px=settings.candidate_spacing_px,
                            band_px=settings.center_band_px)
    for side, pts in (("left", cands.left), ("right", cands.right)):
        if len(pts) == 0:
            raise InvalidInput(
                f"{name}: the fabric region gives no {side} candidates at a "
                f"{settings.candidate_spacing_px}-px grid; it is too small or too narrow"
            )
    return Analysis(segmentation=seg, candidates=cands)


def ingest(
    session: Session,
    store: Store,
    data: bytes,
    settings: Settings,
    *,
    source: str,
    name: str = "upload",
    fabric_code: str | None = None,
    full_area_px: int | None = None,
) -> tuple[Image, bool]:
    """Add one image; returns (row, created). The same bytes twice give the same row.

    ``full_area_px`` overrides the configured flat area, e.g. with the simulated camera's.
    """
    decoded = decode_upload(data, max_bytes=settings.max_upload_bytes,
                            max_pixels=settings.max_image_pixels,
                            min_side=settings.min_image_side, name=name)
    existing = session.scalar(select(Image).where(Image.sha256 == decoded.sha256))
    if existing is not None:
        return existing, False
    fabric_id = None
    if fabric_code is not None:
        fabric_id = session.scalar(select(FabricType.id).where(FabricType.code == fabric_code))
        if fabric_id is None:
            raise InvalidInput(f"unknown fabric type {fabric_code!r}; use I, II, III or IV")
    rgb = normalise(decoded.rgb, settings.image_size)
    result = analyse(rgb, settings, name=name)
    seg = result.segmentation
    store.put(decoded.sha256, data, decoded.ext, encode_png(rgb))
    full = full_area_px or settings.full_area_px
    image = Image(
        sha256=decoded.sha256, source=source, original_name=name[:255], fabric_type_id=fabric_id,
        width=rgb.shape[1], height=rgb.shape[0], mask_area_px=seg.area_px,
        full_area_px=full, coverage=seg.coverage(full),
        centroid_x=seg.centroid[0], centroid_y=seg.centroid[1],
    )
    image.candidates = [
        Candidate(x=int(x), y=int(y), side=side)
        for side, pts in ((Side.left, result.candidates.left),
                          (Side.right, result.candidates.right))
        for x, y in pts
    ]
    try:
        with session.begin_nested():
            session.add(image)
            session.flush()
    except IntegrityError:
        # A concurrent upload of the same bytes won the race: theirs is ours.
        winner = session.scalar(select(Image).where(Image.sha256 == decoded.sha256))
        if winner is None:
            raise
        return winner, False
    return image, True
