"""Training data from the labelled set: the same samples the NPZ export writes.

Each sample is resized to the training resolution: I_seg (grey) by area averaging, the mask
by nearest neighbour, the candidate map by max-pooling (so no candidate vanishes), and I_grasp
re-drawn at the new scale from the two points. Points are normalised to [0, 1], left first.
A horizontal flip mirrors x and swaps left and right, so the left label stays the left arm's.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from flatcell.export import Sample
from flatcell.vision.maps import grasp_map


@dataclass
class Arrays:
    seg: np.ndarray  # (N, 1, S, S) float32 in [0, 1]
    candidates: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    grasp: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    mask: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    points: np.ndarray  # (N, 4) float32, [x_l, y_l, x_r, y_r] / S
    image_ids: np.ndarray  # (N,) int

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, idx: np.ndarray) -> Arrays:
        return Arrays(self.seg[idx], self.candidates[idx], self.grasp[idx], self.mask[idx],
                      self.points[idx], self.image_ids[idx])

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(getattr(self, k)).to(device)
                for k in ("seg", "candidates", "grasp", "mask", "points")}


def _max_pool(img: np.ndarray, size: int) -> np.ndarray:
    h = img.shape[0]
    if h % size:
        return cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)
    k = h // size
    return img.reshape(size, k, size, k).max(axis=(1, 3))


def preprocess(seg_rgb: np.ndarray, mask: np.ndarray, candidates: np.ndarray,
               size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network inputs at ``size``: grey I_seg in [0, 1], mask, candidate map (H×W each)."""
    grey = cv2.cvtColor(seg_rgb, cv2.COLOR_RGB2GRAY) if seg_rgb.ndim == 3 else seg_rgb
    src = grey.shape[0]
    grey = cv2.resize(grey, (size, size), interpolation=cv2.INTER_AREA) if src != size else grey
    m = cv2.resize(mask, (size, size), interpolation=cv2.INTER_NEAREST) if src != size else mask
    c = _max_pool(candidates, size) if src != size else candidates
    return grey.astype(np.float32) / 255.0, m.astype(np.float32), c.astype(np.float32)


def to_arrays(samples: list[Sample], size: int, grasp_radius_px: int) -> Arrays:
    segs, cands, grasps, masks, pts, ids = [], [], [], [], [], []
    for s in samples:
        src = s.mask.shape[0]
        grey, m, c = preprocess(s.seg, s.mask, s.candidates, size)
        scale = size / src
        left = (s.left[0] * scale, s.left[1] * scale)
        right = (s.right[0] * scale, s.right[1] * scale)
        radius = max(1, int(round(grasp_radius_px * scale)))
        segs.append(grey)
        masks.append(m)
        cands.append(c)
        grasps.append(grasp_map((size, size), [left, right], radius_px=radius).astype(np.float32))
        pts.append([left[0] / size, left[1] / size, right[0] / size, right[1] / size])
        ids.append(s.annotation.image_id)
    stack = lambda xs: np.stack(xs)[:, None].astype(np.float32)  # noqa: E731
    return Arrays(stack(segs), stack(cands), stack(grasps), stack(masks),
                  np.array(pts, dtype=np.float32), np.array(ids))


def split(data: Arrays, val_fraction: float, seed: int) -> tuple[Arrays, Arrays]:
    """A held-out split by image (all labels of an image fall on the same side)."""
    images = np.unique(data.image_ids)
    rng = np.random.default_rng(seed)
    held = set(rng.choice(images, size=max(1, int(round(val_fraction * len(images)))),
                          replace=False).tolist())
    is_val = np.array([i in held for i in data.image_ids])
    return data.subset(np.nonzero(~is_val)[0]), data.subset(np.nonzero(is_val)[0])


def flip_batch(batch: dict[str, torch.Tensor], hflip: torch.Tensor,
               vflip: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-sample flips. Horizontal: x → 1 − x and left ↔ right. Vertical: y → 1 − y."""
    out = {}
    for k in ("seg", "candidates", "grasp", "mask"):
        x = batch[k]
        x = torch.where(hflip[:, None, None, None], x.flip(-1), x)
        out[k] = torch.where(vflip[:, None, None, None], x.flip(-2), x)
    p = batch["points"].clone()
    h = hflip
    xl, yl, xr, yr = p[:, 0].clone(), p[:, 1].clone(), p[:, 2].clone(), p[:, 3].clone()
    p[:, 0] = torch.where(h, 1 - xr, xl)
    p[:, 1] = torch.where(h, yr, yl)
    p[:, 2] = torch.where(h, 1 - xl, xr)
    p[:, 3] = torch.where(h, yl, yr)
    p[:, 1] = torch.where(vflip, 1 - p[:, 1], p[:, 1])
    p[:, 3] = torch.where(vflip, 1 - p[:, 3], p[:, 3])
    out["points"] = p
    return out
