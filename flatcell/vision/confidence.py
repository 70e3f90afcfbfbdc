"""When the picture cannot be trusted: reasons to refuse to act, in words.

A policy acts on the mask it is given; a wrong mask (the floor taken for the cloth, the cloth
half out of view) makes it pull on nothing, or on the wrong thing, with no warning. These
checks look at one segmentation (and, for ``jumped``, the one before it) and say why it should
not be acted on, or None:

- ``border``: the mask touches the image's border: the fabric leaves the camera's view, or
  the mask is the table itself.
- ``pieces``: the mask is one piece of several that differ from the table (the background
  model's pipeline): a print in the table's colour split the cloth, and the mask is part of it.
- ``area``: the mask's area is implausible against the flat fabric's (under ``min_coverage`` or
  over ``max_coverage`` of it): not the whole cloth, or more than the cloth.
- ``texture``: the mask looks like the table around it (their colour histograms match): the
  table's own texture was taken for fabric.
- ``jumped``: from one observation to the next, the mask moved or changed more than one pull
  can move a cloth (its overlap with the last one, or its centroid's move).

The thresholds are wide: the paper's starts (60–92% coverage) and every operation's result in
the stored Table 2 trials pass them, while the deliberately bad frames of
``flatcell bench refusals`` are refused (docs/perception.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from flatcell.vision.segment import Segmentation, mask_iou


@dataclass(frozen=True)
class Trust:
    border_px: int = 1  # a mask pixel this close to the border touches it
    min_coverage: float = 0.3
    max_coverage: float = 1.2
    min_piece_share: float = 0.9  # of what differs from the table, the share the mask holds
    max_similarity: float = 0.9  # histogram intersection of the mask and the ring around it
    ring_px: int = 12
    min_overlap: float = 0.35  # IoU with the last observation's mask
    max_move_frac: float = 0.45  # centroid move over the flat cloth's side

    def border(self, seg: Segmentation) -> str | None:
        m, b = seg.mask, self.border_px
        edges = {"top": m[:b].any(), "bottom": m[-b:].any(), "left": m[:, :b].any(),
                 "right": m[:, -b:].any()}
        touched = [name for name, hit in edges.items() if hit]
        if not touched:
            return None
        return (f"the fabric mask touches the image's {' and '.join(touched)} "
                f"edge{'s' if len(touched) > 1 else ''}: the cloth leaves the camera's view, or "
                f"the mask is the table")

    def area(self, seg: Segmentation, full_area_px: float) -> str | None:
        ratio = seg.area_px / float(full_area_px)
        if ratio < self.min_coverage:
            return (f"the fabric mask covers {ratio:.0%} of the flat fabric's area (under "
                    f"{self.min_coverage:.0%}): part of the cloth is missing from the mask")
        if ratio > self.max_coverage:
            return (f"the fabric mask covers {ratio:.0%} of the flat fabric's area (over "
                    f"{self.max_coverage:.0%}): the mask holds more than the cloth — is the "
                    f"flat area measured for this fabric and camera?")
        return None

    def pieces(self, seg: Segmentation) -> str | None:
        if seg.largest_share >= self.min_piece_share:
            return None
        return (f"the fabric mask is one piece of several ({seg.largest_share:.0%} of what "
                f"differs from the table): a print in the table's colour may split the cloth")

    def texture(self, image: np.ndarray, seg: Segmentation) -> str | None:
        if image.ndim != 3:
            return None
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.ring_px + 1,) * 2)
        ring = cv2.dilate(seg.mask, kernel) - seg.mask
        if ring.sum() < 50 or seg.mask.sum() < 50:
            return None
        hsv = cv2.cvtColor(np.ascontiguousarray(image[..., :3]), cv2.COLOR_RGB2HSV)
        bins, ranges = [12, 4, 6], [0, 180, 0, 256, 0, 256]
        inside = cv2.calcHist([hsv], [0, 1, 2], seg.mask, bins, ranges)
        around = cv2.calcHist([hsv], [0, 1, 2], ring.astype(np.uint8), bins, ranges)
        cv2.normalize(inside, inside, 1.0, 0.0, cv2.NORM_L1)
        cv2.normalize(around, around, 1.0, 0.0, cv2.NORM_L1)
        similarity = float(cv2.compareHist(inside, around, cv2.HISTCMP_INTERSECT))
        if similarity > self.max_similarity:
            return (f"the fabric mask looks like the table around it ({similarity:.0%} of their "
                    f"colours match): the table's own texture was taken for fabric")
        return None

    def jumped(self, seg: Segmentation, last: Segmentation, full_area_px: float) -> str | None:
        overlap = mask_iou(seg.mask, last.mask, empty=1.0)
        side = np.sqrt(full_area_px)
        move = float(np.hypot(seg.centroid[0] - last.centroid[0],
                              seg.centroid[1] - last.centroid[1])) / side
        if overlap < self.min_overlap or move > self.max_move_frac:
            return (f"the fabric mask jumped since the last picture (overlap {overlap:.0%}, "
                    f"its centre moved {move:.0%} of the cloth's side): more than one pull "
                    f"can move a cloth")
        return None

    def check(self, image: np.ndarray, seg: Segmentation, full_area_px: float,
              last: Segmentation | None = None) -> str | None:
        """The first reason not to act on this segmentation, or None."""
        return (self.border(seg) or self.pieces(seg) or self.area(seg, full_area_px)
                or self.texture(image, seg)
                or (self.jumped(seg, last, full_area_px) if last is not None else None))
