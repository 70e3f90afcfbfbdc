"""What a policy sees: the observation through the vision pipeline (mask, coverage, candidates,
and whether the picture can be trusted).

One owner for perception's settings (:class:`PerceptionSettings`, from ``FLATCELL_*``): the
labelling page's ingest, exports, episodes, the suggester and the benches all segment and
place candidates through :func:`segment_image` and :func:`perceive`, so a changed setting
changes them all alike.

Segmentation: against the empty table's model when the camera has one
(``flatcell.vision.background``: any table, any fabric), else the paper's white-on-black
pipeline (``flatcell.vision.segment``), unchanged.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from flatcell.config import Settings, default
from flatcell.vision.background import BackgroundModel, segment_on
from flatcell.vision.candidates import CandidateSet, grid_candidates
from flatcell.vision.confidence import Trust
from flatcell.vision.segment import (
    NoFabricError,
    Segmentation,
    largest_component,
    masked,
    segment,
)


@dataclass(frozen=True)
class PerceptionSettings:
    spacing_px: int = default("candidate_spacing_px")
    band_px: int = default("center_band_px")
    min_fraction: float = default("min_fabric_fraction")
    min_contrast: float = default("min_fabric_contrast")
    trust: Trust = field(default_factory=Trust)

    @classmethod
    def of(cls, settings: Settings) -> PerceptionSettings:
        return cls(spacing_px=settings.candidate_spacing_px, band_px=settings.center_band_px,
                   min_fraction=settings.min_fabric_fraction,
                   min_contrast=settings.min_fabric_contrast)


@dataclass(frozen=True)
class Perception:
    image: np.ndarray
    segmentation: Segmentation
    candidates: CandidateSet
    coverage: float
    refusal: str | None = None  # why the picture cannot be trusted (flatcell.vision.confidence)
    method: str = "white-on-black"  # or "background"

    @property
    def outline(self) -> list[list[list[int]]]:
        return outline(self.segmentation.mask)

    @property
    def outline_note(self) -> str | None:
        """What a supervisor should know about the outline though it is acted on, or None:
        a mask completed from pieces (``Segmentation.completed``)."""
        if not self.segmentation.completed:
            return None
        return ("completed: the cloth's print has the table's own colour, so its pieces were "
                "joined and its edge's notches closed; where the print meets the edge, the "
                "outline may be off")


def segment_image(image: np.ndarray, settings: PerceptionSettings = PerceptionSettings(), *,
                  background: BackgroundModel | None = None) -> Segmentation:
    """The fabric's mask: against the background model if there is one, else white on black.
    Raises NoFabricError when there is none."""
    if background is not None:
        return segment_on(image, background, min_fraction=settings.min_fraction)
    return segment(image, min_fraction=settings.min_fraction, min_contrast=settings.min_contrast)


def perceive(image: np.ndarray, *, full_area_px: float,
             settings: PerceptionSettings = PerceptionSettings(),
             background: BackgroundModel | None = None,
             last: Segmentation | None = None) -> Perception:
    """The same pipeline for camera images and renders: segment, coverage, candidates, and the
    confidence check (``last``: the previous observation's mask, for the jump check)."""
    seg = segment_image(image, settings, background=background)
    cands = grid_candidates(seg.mask, seg.centroid[0], spacing_px=settings.spacing_px,
                            band_px=settings.band_px)
    return Perception(image=image, segmentation=seg, candidates=cands,
                      coverage=seg.coverage(full_area_px),
                      refusal=settings.trust.check(image, seg, full_area_px, last),
                      method="white-on-black" if background is None else "background")


def nothing_seen(image: np.ndarray, why: str, *, background: bool) -> Perception:
    """A picture with no fabric in it (the table empty, the cloth out of view): an empty mask,
    no candidates, coverage 0, refused with ``why`` (the NoFabricError's words): a trial ends
    refused on it, never acted on, where the error used to end the whole job."""
    h, w = image.shape[:2]
    empty = np.zeros((h, w), np.uint8)
    seg = Segmentation(mask=empty, seg=masked(image, empty), area_px=0,
                       centroid=(w / 2.0, h / 2.0), threshold=float("nan"), largest_share=0.0)
    none = np.zeros((0, 2), np.int32)
    return Perception(image=image, segmentation=seg,
                      candidates=CandidateSet(left=none, right=none, center_x=w / 2.0),
                      coverage=0.0, refusal=why,
                      method="background" if background else "white-on-black")


def perceive_outlined(image: np.ndarray, polygons: list[list[list[int]]], *, full_area_px: float,
                      settings: PerceptionSettings = PerceptionSettings()) -> Perception:
    """A stored picture perceived again from the mask it was perceived with, filled from its
    stored outline (``outline``): for a picture segmented against a background model that is
    not kept with it (a textured render's), which white-on-black would segment wrongly.
    Raises NoFabricError when the outline encloses nothing."""
    fill = np.zeros(image.shape[:2], np.uint8)
    cv2.fillPoly(fill, [np.asarray(p, np.int32) for p in polygons], 1)
    found = largest_component(fill)
    if found is None:
        raise NoFabricError("the stored outline encloses no fabric")
    mask, area, centroid = found
    seg = Segmentation(mask=mask, seg=masked(image, mask), area_px=area, centroid=centroid,
                       threshold=float("nan"))
    cands = grid_candidates(mask, centroid[0], spacing_px=settings.spacing_px,
                            band_px=settings.band_px)
    return Perception(image=image, segmentation=seg, candidates=cands,
                      coverage=seg.coverage(full_area_px), method="stored outline")


def outline(mask: np.ndarray, *, tolerance_px: float = 1.0) -> list[list[list[int]]]:
    """The mask's outer boundary as polygons of [x, y] pixels (simplified to ``tolerance_px``):
    what the labelling page and the trial view draw over the image."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_SIMPLE)
    polys = [cv2.approxPolyDP(c, tolerance_px, True)[:, 0, :] for c in contours]
    return [p.astype(int).tolist() for p in polys if len(p) >= 3]


def measure_flat_area(image: np.ndarray, settings: PerceptionSettings = PerceptionSettings(), *,
                      background: BackgroundModel | None = None) -> int:
    """The flat fabric's area in pixels, from a picture of it laid flat (segmented as every
    observation is). Refused when the picture cannot be a whole flat cloth: the mask touches
    the image's border, it is one piece of several, or it was completed across a print in the
    table's colour (whose squares on the cloth's edge cannot be told from the table: the area
    would be short of them)."""
    seg = segment_image(image, settings, background=background)
    touches = settings.trust.border(seg)
    if touches is not None:
        raise ValueError(f"cannot measure the flat area: {touches}")
    why = settings.trust.pieces(seg)
    if why is None and seg.completed:
        why = ("the cloth's print is the table's own colour, so its squares on the edge cannot "
               "be told from the table")
    if why is not None:
        raise ValueError(f"cannot measure the flat area: {why}; lay it on a table of another "
                         f"colour")
    return seg.area_px


def save_flat_area(path: Path, area_px: int, *, source: str, method: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"area_px": int(area_px), "source": source, "method": method,
                               "measured_at": dt.datetime.now(dt.UTC).isoformat()}) + "\n")
    tmp.replace(path)


def load_flat_area(path: Path) -> int | None:
    """The measured flat area, or None when none was measured."""
    if not path.exists():
        return None
    try:
        area = int(json.loads(path.read_text())["area_px"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path.name} is not a flat-area record ({exc}); measure it again "
                         f"with `flatcell perception flat-area`") from None
    if area <= 0:
        raise ValueError(f"{path.name} holds a flat area of {area} px; measure it again")
    return area
