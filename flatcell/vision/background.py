"""Fabric against a model of the empty table: for any table and any fabric.

The paper's pipeline (``segment``) assumes white fabric on a black table: the brighter part of
the image is fabric. A real cell's camera may look at a light wooden floor, a green mat with
tape markers, or a dark garment. With a :class:`BackgroundModel` (the empty table, a few frames,
captured once with ``flatcell calibrate background``), fabric is what differs from the table:

1. Both images median-filtered (``DENOISE_PX``: the sensor's noise goes, the cloth's edge
   stays where it is) and in CIE L*a*b*; the difference per pixel, lightness and colour, in units of
   the table's own per-pixel variation (its noise and texture), with an absolute floor. Without
   the smoothing a noisy camera's cut (six times its per-pixel noise) rose above a coloured
   cloth's difference from a grey table: on the studio set's noisiest draws half a checked
   cloth was left out.
2. Shadows are not fabric: a pixel darker than the table by a common factor whose local texture
   still matches the table's (normalised cross-correlation over a 7×7 patch) is the table in
   shadow. On a textureless table a shadow cannot be told from a grey cloth by one frame, and
   is counted as fabric (light the cell so the arms' shadows fall outside the view).
   The cut is a hysteresis: a pixel over ``WEAK_CUT`` of it counts where it touches one over
   the whole cut, so a print's light squares a little off the table's colour stay with the
   cloth (on the studio set's noisiest draws they were left out at the cloth's edge).
3. Close, open, the largest connected component, its holes filled (a printed pattern whose
   colour is the table's leaves holes; the cloth has none).
4. A print whose light colour *is* the table's: its dark squares touch only at their corners
   and come apart. While no region holds ``JOIN_SHARE`` of what differs from the table, the
   pieces are closed with ever larger discs (``_joined``); and where the filled holes are over
   ``HOLE_SHARE`` of the mask, the notches such squares leave on the cloth's edge are closed
   with a disc twice a typical hole's side (``_print_filled``). Pieces that enclose none of the
   table's colour (two garments, a shadow beside the cloth), or lie further apart than the
   largest disc, stay apart. The share of what differs that the mask holds is kept
   (``largest_share``): the confidence check refuses a mask under 90% of it, and a flat area
   measured from one (``flatcell.vision.confidence.Trust.pieces``). A mask completed so says
   it (``Segmentation.completed``): it is acted on, but no flat area is measured from it.

The result is the same :class:`Segmentation` as ``segment`` gives, so everything after it
(coverage, candidates, the networks' input) is unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from flatcell.vision.segment import (
    NoFabricError,
    Segmentation,
    largest_component,
    masked,
    to_gray,
)

NOISE_FLOOR = 2.0  # ΔE: no pixel of the table is trusted to vary less than this
MIN_DELTA_E = 10.0  # ΔE: a pixel differing from the table by less is never fabric
Z_SCORE = 6.0  # in units of the table's per-pixel variation
DENOISE_PX = 3  # the median filter both the table's frames and each image get first
WEAK_CUT = 0.7  # hysteresis: what touches fabric needs only this share of the cut
JOIN_SHARE = 0.9  # pieces: joined until one region holds this share of what differs
JOIN_MAX_FRACTION = 0.1  # the largest disc that joins them, of the image's side
HOLE_SHARE = 0.05  # holes this much of the filled mask: a print in the table's colour
PRINT_FACTOR = 2.0  # the disc that closes such a print's notches, over a typical hole's side
PRINT_MAX_FRACTION = 0.16  # and at most this much of the image's side


def _lab(image: np.ndarray) -> np.ndarray:
    rgb = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    smooth = cv2.medianBlur(np.ascontiguousarray(rgb[..., :3]), DENOISE_PX)
    return cv2.cvtColor(smooth.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)


@dataclass(frozen=True)
class BackgroundModel:
    """The empty table as the camera sees it: mean L*a*b* per pixel and its variation."""

    mean: np.ndarray  # H×W×3 float32 L*a*b*
    spread: np.ndarray  # H×W float32, ΔE units: per-pixel noise, at least NOISE_FLOOR
    grey: np.ndarray  # H×W float32, the mean frame's grey (for the shadow test)

    @classmethod
    def fit(cls, frames: list[np.ndarray]) -> BackgroundModel:
        """From one or more frames of the empty table (more frames: a better noise estimate)."""
        if not frames:
            raise ValueError("a background model needs at least one frame of the empty table")
        shape = frames[0].shape
        if any(f.shape != shape for f in frames):
            raise ValueError("the background frames differ in size")
        labs = np.stack([_lab(f) for f in frames])
        mean = labs.mean(axis=0)
        if len(frames) > 1:
            spread = np.sqrt(((labs - mean) ** 2).sum(axis=3).mean(axis=0))
        else:
            spread = np.zeros(shape[:2], np.float32)
        spread = np.maximum(cv2.GaussianBlur(spread.astype(np.float32), (0, 0), 2.0),
                            NOISE_FLOOR)
        grey = np.stack([to_gray(f) for f in frames]).astype(np.float32).mean(axis=0)
        return cls(mean=mean.astype(np.float32), spread=spread.astype(np.float32), grey=grey)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.mean.shape[0]), int(self.mean.shape[1]))

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, mean=self.mean, spread=self.spread, grey=self.grey)
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> BackgroundModel:
        with np.load(path) as z:
            return cls(mean=z["mean"], spread=z["spread"], grey=z["grey"])

    def difference(self, image: np.ndarray) -> np.ndarray:
        """ΔE from the table per pixel, over the table's variation there."""
        delta = _lab(image) - self.mean
        return np.sqrt((delta ** 2).sum(axis=2))

    def shadow(self, image: np.ndarray, candidate: np.ndarray) -> np.ndarray:
        """Of the ``candidate`` pixels, those that are the table in shadow: darker by a common
        factor (0.3–0.95) with the table's texture still there."""
        grey = to_gray(image).astype(np.float32)
        ratio = (grey + 1.0) / (self.grey + 1.0)
        darker = (ratio > 0.3) & (ratio < 0.95)
        k = (7, 7)
        mu_i, mu_b = cv2.blur(grey, k), cv2.blur(self.grey, k)
        var_i = cv2.blur(grey * grey, k) - mu_i ** 2
        var_b = cv2.blur(self.grey * self.grey, k) - mu_b ** 2
        cov = cv2.blur(grey * self.grey, k) - mu_i * mu_b
        textured = var_b > 4.0 * float(np.median(self.spread)) ** 2 + 4.0
        ncc = cov / np.sqrt(np.maximum(var_i, 1e-3) * np.maximum(var_b, 1e-3))
        return candidate & darker & textured & (ncc > 0.6)


def segment_on(image: np.ndarray, background: BackgroundModel, *, kernel_px: int = 5,
               min_fraction: float = 0.01, weak_cut: float = WEAK_CUT) -> Segmentation:
    """The fabric: what differs from the empty table (module docstring)."""
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got {image.dtype}")
    if image.shape[:2] != background.shape:
        raise ValueError(f"the image is {image.shape[1]}×{image.shape[0]} but the background "
                         f"model is {background.shape[1]}×{background.shape[0]}: capture it "
                         f"again for this camera")
    diff = background.difference(image)
    cut = np.maximum(MIN_DELTA_E, Z_SCORE * background.spread)
    fabric = _hysteresis(diff, cut, weak_cut)
    fabric &= ~background.shadow(image, fabric)
    binary = fabric.astype(np.uint8) * 255
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel_px, kernel_px))
    # Close first: where a printed pattern's edge blends to the table's colour, thin gaps
    # split the cloth, and opening first would erase the stripes between them.
    closed = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, kernel)
    opened = cv2.morphologyEx(closed, cv2.MORPH_OPEN, kernel)
    region = largest_component(opened)
    if region is None:
        raise NoFabricError("no fabric found: nothing differs from the empty table")
    differs = int(np.count_nonzero(opened))  # at least the region's pixels
    largest = region
    if region[1] < JOIN_SHARE * differs:
        region = _joined(opened, differs, region)
    joined = region is not largest  # the pieces were joined (else the largest is kept)
    mask, notched = _print_filled(region[0])  # its area and centroid change with holes filled
    area = int(mask.sum())
    if area < min_fraction * mask.size:
        pieces = (f"; {differs} px differ in pieces (a print in the table's colour?)"
                  if differs >= min_fraction * mask.size else "")
        raise NoFabricError(f"no fabric found: the largest region that differs from the table "
                            f"covers {area} px, under {min_fraction:.1%} of the image{pieces}")
    ys, xs = np.nonzero(mask)
    return Segmentation(mask=mask, seg=masked(image, mask), area_px=area,
                        centroid=(float(xs.mean()), float(ys.mean())),
                        threshold=float(np.median(cut)),
                        largest_share=region[1] / differs, completed=joined or notched)


def _hysteresis(diff: np.ndarray, cut: np.ndarray, weak_cut: float) -> np.ndarray:
    """Fabric: what differs from the table by more than ``cut``, and what differs by more than
    ``weak_cut`` of it where it touches that (a print's light squares a little off the table's
    colour; lone noise at the weak cut touches nothing). ``weak_cut`` 1: the cut alone."""
    strong = diff > cut
    if weak_cut >= 1.0:
        return strong
    weak = (diff > weak_cut * cut).astype(np.uint8)
    count, labels = cv2.connectedComponents(weak, connectivity=8)
    keep = np.zeros(count, bool)
    keep[np.unique(labels[strong])] = True
    keep[0] = False
    return keep[labels]


def _joined(opened: np.ndarray, differs: int,
            region: tuple[np.ndarray, int, tuple[float, float]]
            ) -> tuple[np.ndarray, int, tuple[float, float]]:
    """The pieces of a print whose light colour is the table's, joined: closed with ever larger
    discs (up to ``JOIN_MAX_FRACTION`` of the image's side) until one region holds
    ``JOIN_SHARE`` of what differs from the table *and encloses the table's colour* (its holes
    are over ``HOLE_SHARE`` of it: the light squares between the dark ones). Pieces that
    enclose nothing (two garments side by side, a shadow beside the cloth) are not one cloth,
    however close: the region given is kept, and the confidence check refuses it."""
    largest = max(3, round(JOIN_MAX_FRACTION * min(opened.shape)))
    for side in range(9, largest + 1, 4):
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side, side))
        joined = largest_component(cv2.morphologyEx(opened, cv2.MORPH_CLOSE, disc))
        if joined is None:
            break
        # what differs from the table, the joined region holds (not the pixels the disc added)
        held = int(np.count_nonzero(opened & joined[0]))
        if held >= JOIN_SHARE * differs:
            return (joined[0], held, joined[2]) if _encloses_print(joined[0])[0] else region
    return region


def _encloses_print(region: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray]:
    """Whether the region's holes hold over ``HOLE_SHARE`` of it filled (a print whose colour
    is the table's: the cloth itself has no holes), the region filled, and its holes."""
    filled = fill_holes(region)
    holes = (filled > region).astype(np.uint8)
    return bool(holes.sum() >= HOLE_SHARE * filled.sum()), filled, holes


def _print_filled(region: np.ndarray) -> tuple[np.ndarray, bool]:
    """The region with its holes filled and, where they say a print's colour is the table's
    (``_encloses_print``), the notches such squares leave on the cloth's edge closed too: with
    a disc ``PRINT_FACTOR`` times a typical hole's side (a disc leaves an arc unfilled at the
    notch's mouth: half the notch's width deep for a disc as wide as it, an eighth for one
    twice as wide). The second value: whether the notches were closed."""
    printed, filled, holes = _encloses_print(region)
    if not printed:
        return filled, False
    _, _, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
    side = float(np.sqrt(np.median(stats[1:, cv2.CC_STAT_AREA])))
    largest = max(3, round(PRINT_MAX_FRACTION * min(region.shape)))
    width = int(min(largest, max(9, round(PRINT_FACTOR * side)))) | 1
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (width, width))
    return fill_holes(cv2.morphologyEx(filled, cv2.MORPH_CLOSE, disc)), True


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """The mask with every region it encloses filled."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(mask)
    cv2.drawContours(out, contours, -1, 1, thickness=cv2.FILLED)
    return out
