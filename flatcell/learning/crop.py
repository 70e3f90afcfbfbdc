"""The networks' view of an image: a square crop around the fabric, resized to the input size.

The flat cloth covers about 128×128 of the 256×256 camera image, so the whole image at the
network's input wastes three quarters of the pixels on black table. A crop of at least
``min_side`` pixels around the mask's bounding box (grown when the cloth is larger), resized to
``size``, keeps the cloth's detail at a fraction of the cost.

Points convert both ways with the same affine map that ``cv2.resize`` applies to pixel centres
(pixel i's centre at coordinate i): ``net = (src − x0 + ½)·size/side − ½``. ``to_source`` is its
exact inverse, so a point that goes in comes back to the same pixel. The networks' actions are
normalised with pixel edges at 0 and 1 (``to_unit``/``from_unit``), so that a horizontal flip of
the input is exactly x ↦ 1 − x.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Crop:
    x0: int  # the crop's top-left corner in source pixels (may lie outside the image)
    y0: int
    side: int  # the crop's side in source pixels
    size: int  # the network's input side

    @property
    def scale(self) -> float:
        return self.size / self.side

    @classmethod
    def whole(cls, source_side: int, size: int) -> Crop:
        """No crop: the whole (square) image resized to ``size`` (the paper's input)."""
        return cls(0, 0, source_side, size)

    @classmethod
    def around(cls, mask: np.ndarray, size: int, *, min_side: int, margin: int = 6) -> Crop:
        """A square of at least ``min_side`` px centred on the mask's bounding box."""
        ys, xs = np.nonzero(mask)
        if len(xs) == 0:
            return cls.whole(mask.shape[0], size)
        x_lo, x_hi, y_lo, y_hi = int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())
        side = max(min_side, x_hi - x_lo + 1 + 2 * margin, y_hi - y_lo + 1 + 2 * margin)
        x0 = (x_lo + x_hi + 1 - side) // 2
        y0 = (y_lo + y_hi + 1 - side) // 2
        return cls(x0, y0, side, size)

    def to_net(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) source pixels (x, y) → network pixels."""
        origin = np.array([self.x0, self.y0], dtype=float)
        return (np.asarray(points, dtype=float) - origin + 0.5) * self.scale - 0.5

    def to_source(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) network pixels → source pixels; the inverse of ``to_net``."""
        origin = np.array([self.x0, self.y0], dtype=float)
        return (np.asarray(points, dtype=float) + 0.5) / self.scale - 0.5 + origin

    def to_unit(self, points: np.ndarray) -> np.ndarray:
        """Source pixels → the networks' normalised coordinates: pixel edges at 0 and 1, so a
        flip of the input is exactly a ↦ 1 − a."""
        return (self.to_net(points) + 0.5) / self.size

    def from_unit(self, a: np.ndarray) -> np.ndarray:
        """The inverse of ``to_unit``: normalised network coordinates → source pixels."""
        return self.to_source(np.asarray(a, dtype=float) * self.size - 0.5)

    def cut(self, image: np.ndarray) -> np.ndarray:
        """The crop of ``image`` (zero outside the source), side × side, not yet resized."""
        h, w = image.shape[:2]
        out = np.zeros((self.side, self.side, *image.shape[2:]), dtype=image.dtype)
        sx0, sy0 = max(self.x0, 0), max(self.y0, 0)
        sx1, sy1 = min(self.x0 + self.side, w), min(self.y0 + self.side, h)
        if sx1 > sx0 and sy1 > sy0:
            out[sy0 - self.y0:sy1 - self.y0, sx0 - self.x0:sx1 - self.x0] = image[sy0:sy1, sx0:sx1]
        return out

    def resize(self, image: np.ndarray, *, nearest: bool = False) -> np.ndarray:
        """Cut and resize to ``size``: area averaging for images, nearest for masks."""
        cut = self.cut(image)
        if self.side == self.size:
            return cut
        interp = cv2.INTER_NEAREST_EXACT if nearest else (
            cv2.INTER_AREA if self.side > self.size else cv2.INTER_LINEAR)
        return cv2.resize(cut, (self.size, self.size), interpolation=interp)

    def to_source_map(self, net_map: np.ndarray, source_shape: tuple[int, int]) -> np.ndarray:
        """A map at the network's size laid back over the source image (zero outside the crop)."""
        s = self.scale
        m = np.array([[s, 0.0, (0.5 - self.x0) * s - 0.5], [0.0, s, (0.5 - self.y0) * s - 0.5]])
        return cv2.warpAffine(net_map.astype(np.float32), m, (source_shape[1], source_shape[0]),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)

    def point_map(self, points: np.ndarray) -> np.ndarray:
        """float32 {0, 1} at ``size``: one pixel per source point that lands inside."""
        out = np.zeros((self.size, self.size), dtype=np.float32)
        if len(points):
            p = np.rint(self.to_net(points)).astype(int)
            inside = (p >= 0).all(axis=1) & (p < self.size).all(axis=1)
            out[p[inside, 1], p[inside, 0]] = 1.0
        return out
