"""White fabric on a black table → mask, I_seg, coverage (paper §3.3.1's pipeline)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


class NoFabricError(ValueError):
    """The image holds no fabric region this pipeline can trust."""


@dataclass(frozen=True)
class Segmentation:
    mask: np.ndarray  # uint8 {0,1}, H×W: the largest connected bright component
    seg: np.ndarray  # the input image with the background set to 0 (I_seg)
    area_px: int
    centroid: tuple[float, float]  # (x, y) in pixels
    threshold: float
    # of every region that passed the threshold and the opening, the share the mask's region
    # holds (1.0: one piece; the background model's pipeline measures it)
    largest_share: float = 1.0
    # the background model's pipeline completed the mask across a print in the table's own
    # colour (its pieces joined, the notches on its edge closed): its outline there is a guess
    completed: bool = False

    def coverage(self, full_area_px: float) -> float:
        """Mask area over the area of the fully flat fabric (the paper's A / A_full), at most 1.

        A mask larger than the flat fabric (an upload from another camera or fabric than
        FLATCELL_FULL_AREA_PX was measured for, or the fabric seen with something beside it)
        is not "more than flat": its coverage is 1, and the reward's A_full − A stays ≥ 0.
        The raw area stays with the image (mask_area_px beside full_area_px)."""
        return min(1.0, self.area_px / float(full_area_px))


def mask_iou(a: np.ndarray, b: np.ndarray, *, empty: float = 0.0) -> float:
    """Intersection over union of two masks (``empty`` when both are empty)."""
    union = float(np.logical_or(a, b).sum())
    return float(np.logical_and(a, b).sum()) / union if union else empty


def largest_component(binary: np.ndarray) -> tuple[np.ndarray, int, tuple[float, float]] | None:
    """The largest 8-connected region of a binary image: its {0, 1} mask, area and centroid
    (x, y); None when there is none."""
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if count < 2:
        return None
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    cx, cy = centroids[largest]
    return ((labels == largest).astype(np.uint8), int(stats[largest, cv2.CC_STAT_AREA]),
            (float(cx), float(cy)))


def masked(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The image with everything off the mask set to 0 (I_seg)."""
    return image * (mask[..., None] if image.ndim == 3 else mask)


def to_gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def segment(
    image: np.ndarray,
    *,
    kernel_px: int = 5,
    min_fraction: float = 0.01,
    min_contrast: float = 40.0,
) -> Segmentation:
    """Otsu threshold, morphological open then close, keep the largest connected component.

    Raises NoFabricError when nothing bright enough stands out from the background: an
    all-black frame, noise alone, or a region smaller than ``min_fraction`` of the image.
    """
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    gray = to_gray(image)
    threshold, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel_px, kernel_px))
    binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, kernel)
    binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, kernel)
    region = largest_component(binary)
    if region is None:
        raise NoFabricError("no fabric found: nothing stands out from the black background")
    mask, area, centroid = region
    if area < min_fraction * gray.size:
        raise NoFabricError(
            f"no fabric found: the largest bright region covers {area} px, "
            f"under {min_fraction:.1%} of the image"
        )
    contrast = float(gray[mask == 1].mean() - gray[mask == 0].mean()) if area < gray.size else 0.0
    if contrast < min_contrast:
        raise NoFabricError(
            f"no fabric found: the region is only {contrast:.0f} grey levels brighter than "
            f"the background (need {min_contrast:.0f}); is the background black?"
        )
    return Segmentation(mask=mask, seg=masked(image, mask), area_px=area, centroid=centroid,
                        threshold=float(threshold))
