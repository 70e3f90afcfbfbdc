"""The dual-arm wrinkle-detection baseline of the paper's Table 2 (its ref. [9]), our version.

1. Wrinkles are ridges and valleys of the shading: the Hessian of the smoothed grey image
   inside the mask eroded by the filter's reach (3σ of the blur and the 3×3 derivative's
   pixel), ridge strength = the largest absolute eigenvalue. The cloth's outline against the
   table is itself a strong step: eroding less would take the ring just inside it for a
   wrinkle (version 1 eroded by 3 px, and on an evenly lit cloth found that ring).
2. Strong pixels (above the 90th percentile inside the cloth, and above an absolute floor)
   form connected components; the largest by summed strength is *the* wrinkle.
3. Its direction is the principal axis of its pixels; the two points go across it,
   perpendicular, through its centre, each ``spread`` × √(mask area) from the centre (about
   9 cm on the 350 mm cloth), snapped to the nearest candidate on its arm's side.
4. No wrinkle at all: pull across the cloth's short axis through its centroid.
"""

from __future__ import annotations

import cv2
import numpy as np

from flatcell.cell import Action
from flatcell.perception import Perception
from flatcell.policies import Policy


def ridge_strength(gray: np.ndarray, mask: np.ndarray, sigma: float = 2.0) -> np.ndarray:
    g = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), sigma)
    gxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3)
    gyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3)
    gxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3)
    root = np.sqrt(((gxx - gyy) * 0.5) ** 2 + gxy**2)
    lam = np.maximum(np.abs(0.5 * (gxx + gyy) + root), np.abs(0.5 * (gxx + gyy) - root))
    reach = int(np.ceil(3 * sigma)) + 1  # how far inside the outline its step still shows
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    inner = cv2.erode(mask.astype(np.uint8), disc)
    return lam * inner


class WrinkleBaseline(Policy):
    name = "wrinkle"
    version = "2"  # 2: the outline's ring is no longer taken for a wrinkle

    def __init__(self, *, spread: float = 0.3, min_strength: float = 4.0) -> None:
        self.spread = spread
        self.min_strength = min_strength

    def largest_wrinkle(self, seen: Perception) -> tuple[np.ndarray, np.ndarray] | None:
        """(centre, unit direction along the wrinkle), or None."""
        gray = cv2.cvtColor(seen.image, cv2.COLOR_RGB2GRAY)
        strength = ridge_strength(gray, seen.segmentation.mask)
        inside = strength[strength > 0]
        if inside.size == 0:
            return None
        thresh = max(float(np.percentile(inside, 90)), self.min_strength)
        strong = (strength > thresh).astype(np.uint8)
        count, labels = cv2.connectedComponents(strong, connectivity=8)
        if count < 2:
            return None
        sums = np.bincount(labels.ravel(), weights=strength.ravel(), minlength=count)[1:]
        best = 1 + int(np.argmax(sums))
        ys, xs = np.nonzero(labels == best)
        if len(xs) < 5:
            return None
        pts = np.column_stack([xs, ys]).astype(float)
        centre = pts.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((pts - centre).T))
        return centre, vecs[:, -1]

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        offset = self.spread * np.sqrt(seen.segmentation.area_px)
        found = self.largest_wrinkle(seen)
        if found is None:
            ys, xs = np.nonzero(seen.segmentation.mask)
            pts = np.column_stack([xs, ys]).astype(float)
            centre = pts.mean(axis=0)
            _, vecs = np.linalg.eigh(np.cov((pts - centre).T))
            across = vecs[:, 0]
        else:
            centre, direction = found
            across = np.array([-direction[1], direction[0]])
        a, b = centre - offset * across, centre + offset * across
        left_goal, right_goal = (a, b) if a[0] <= b[0] else (b, a)
        c = seen.candidates
        left = c.left[np.argmin(np.linalg.norm(c.left - left_goal, axis=1))]
        right = c.right[np.argmin(np.linalg.norm(c.right - right_goal, axis=1))]
        return Action(left=(float(left[0]), float(left[1])),
                      right=(float(right[0]), float(right[1])))
