"""What a policy sees: the observation through the vision pipeline (mask, coverage, candidates)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatcell.config import default
from flatcell.vision.candidates import CandidateSet, grid_candidates
from flatcell.vision.segment import Segmentation, segment


@dataclass(frozen=True)
class Perception:
    image: np.ndarray
    segmentation: Segmentation
    candidates: CandidateSet
    coverage: float


def perceive(image: np.ndarray, *, full_area_px: float,
             spacing_px: int = default("candidate_spacing_px"),
             band_px: int = default("center_band_px")) -> Perception:
    """The same pipeline for camera images and renders: segment, coverage, candidates."""
    seg = segment(image)
    cands = grid_candidates(seg.mask, seg.centroid[0], spacing_px=spacing_px, band_px=band_px)
    return Perception(image=image, segmentation=seg, candidates=cands,
                      coverage=seg.coverage(full_area_px))
