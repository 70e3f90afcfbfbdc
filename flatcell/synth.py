"""Seeded synthetic images of deformed white fabric on a black table.

A stand-in source of images to label until the simulated cell renders real ones: a square of
the flat fabric's area, rotated, compressed in-plane, its corners jittered and sometimes one
folded under, shaded with wrinkle stripes. Known by construction, so tests can check against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from flatcell.config import default


@dataclass(frozen=True)
class SynthFabric:
    image: np.ndarray  # H×W×3 uint8 RGB
    polygon: np.ndarray  # (K, 2) float, the fabric outline in pixels
    area_px: float  # polygon area


def synth_fabric(seed: int, *, size: int = default("image_size"),
                 full_area_px: int = default("full_area_px")) -> SynthFabric:
    rng = np.random.default_rng(seed)
    side = float(np.sqrt(full_area_px))
    half = side / 2.0
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    # In-plane compression along a random axis, plus corner jitter.
    axis = rng.uniform(0, np.pi)
    c, s = np.cos(axis), np.sin(axis)
    rot_axis = np.array([[c, -s], [s, c]])
    squeeze = np.diag([rng.uniform(0.65, 0.98), rng.uniform(0.9, 1.0)])
    pts = square @ rot_axis @ squeeze @ rot_axis.T
    pts += rng.normal(0.0, side * 0.03, size=pts.shape)
    if rng.random() < 0.4:  # fold one corner under: cut it off along a chord
        k = int(rng.integers(4))
        a, b, prev = pts[k], pts[(k + 1) % 4], pts[(k - 1) % 4]
        t = rng.uniform(0.2, 0.4)
        pts = np.insert(np.delete(pts, k, axis=0), k, [a + t * (prev - a), a + t * (b - a)], axis=0)
    theta = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(theta), np.sin(theta)
    pts = pts @ np.array([[c, -s], [s, c]]).T
    pts += np.array([size / 2.0, size / 2.0]) + rng.normal(0.0, size * 0.03, size=2)

    image = np.zeros((size, size, 3), dtype=np.float32)
    mask = np.zeros((size, size), dtype=np.uint8)
    cv2.fillPoly(mask, [np.round(pts).astype(np.int32)], 1)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    wave_dir = rng.uniform(0, np.pi)
    u = xx * np.cos(wave_dir) + yy * np.sin(wave_dir)
    shade = 0.82 + 0.12 * np.sin(u / rng.uniform(4.0, 9.0) + rng.uniform(0, 2 * np.pi))
    shade *= 0.95 + 0.05 * np.sin(xx / 23.0 + yy / 31.0)
    image[mask == 1] = (255.0 * shade[mask == 1])[:, None]
    image += rng.normal(0.0, 3.0, size=image.shape)
    img = np.clip(image, 0, 255).astype(np.uint8)
    return SynthFabric(image=img, polygon=pts,
                       area_px=float(cv2.contourArea(pts.astype(np.float32))))
