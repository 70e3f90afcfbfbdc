"""Training data from the labelled set: the same samples the NPZ export writes.

Each sample is seen as the policy will see it: cropped around the fabric (or not, see
`flatcell.learning.crop`) and resized to the training resolution. I_seg (grey) by area
averaging, the mask by nearest neighbour, the candidate map re-drawn one pixel per candidate at
the new scale (so no candidate vanishes), and I_grasp re-drawn from the two points. Points are
normalised by the crop (`Crop.to_unit`), left first: a = [x_l, y_l, x_r, y_r] in [0, 1].
A horizontal flip mirrors x and swaps left and right, so the left label stays the left arm's.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from flatcell.export import Sample
from flatcell.learning.crop import Crop
from flatcell.vision.maps import grasp_map


@dataclass
class Arrays:
    seg: np.ndarray  # (N, 1, S, S) float32 in [0, 1]
    candidates: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    grasp: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    mask: np.ndarray  # (N, 1, S, S) float32 {0, 1}
    points: np.ndarray  # (N, 4) float32, [x_l, y_l, x_r, y_r], Crop.to_unit of each
    image_ids: np.ndarray  # (N,) int

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, idx: np.ndarray) -> Arrays:
        return Arrays(self.seg[idx], self.candidates[idx], self.grasp[idx], self.mask[idx],
                      self.points[idx], self.image_ids[idx])

    def tensors(self, device: str = "cpu") -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(getattr(self, k)).to(device)
                for k in ("seg", "candidates", "grasp", "mask", "points")}


def crop_for(mask: np.ndarray, size: int, crop_side: int | None) -> Crop:
    """The network's view: a crop of at least ``crop_side`` px around the fabric, or the
    whole image when ``crop_side`` is None (the paper's input)."""
    if crop_side is None:
        return Crop.whole(mask.shape[0], size)
    return Crop.around(mask, size, min_side=crop_side)


# The clean render's fabric in grey (flat parts 0.808; slopes darker, p10 ≈ 0.57): what
# ``canonical`` maps any fabric's grey to.
CANONICAL_MEDIAN, CANONICAL_SPREAD = 0.808, 0.24


def canonical(grey: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The fabric's grey mapped to the clean render's range: its median to 0.808 and its
    median − 10th percentile (the shading's darkening) to 0.24, the table kept at 0. A dark
    garment, a colour or another exposure look alike to the networks; the clean render is
    left almost as it is (its statistics are the targets)."""
    inside = mask > 0
    if inside.sum() < 16:
        return grey
    v = grey[inside]
    med, lo = float(np.median(v)), float(np.percentile(v, 10))
    scale = CANONICAL_SPREAD / max(med - lo, 0.03)
    out = np.clip(CANONICAL_MEDIAN + (grey - med) * scale, 0.0, 1.0)
    return (out * inside).astype(np.float32)


def preprocess(seg_rgb: np.ndarray, mask: np.ndarray, candidates: np.ndarray,
               crop: Crop, *, norm: str = "none") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network inputs at ``crop.size``: grey I_seg in [0, 1], mask, candidate map (H×W each).

    ``candidates`` are the (N, 2) candidate points in source pixels. ``norm``: "none" (the
    paper's input) or "canonical" (the fabric's grey mapped to the clean render's range, for
    policies trained on varied pictures; see ``canonical``).
    """
    grey = cv2.cvtColor(seg_rgb, cv2.COLOR_RGB2GRAY) if seg_rgb.ndim == 3 else seg_rgb
    grey = crop.resize(grey)
    m = crop.resize(mask, nearest=True)
    g = grey.astype(np.float32) / 255.0
    if norm == "canonical":
        g = canonical(g, m)
    return g, m.astype(np.float32), crop.point_map(candidates)


def to_arrays(samples: list[Sample], size: int, grasp_radius_px: int,
              crop_side: int | None = None, min_radius: int = 1) -> Arrays:
    """``grasp_radius_px`` is I_grasp's disc radius in source pixels; at the network's scale it
    is never under ``min_radius`` network pixels (a 1-px disc gives the PN little to learn)."""
    segs, cands, grasps, masks, pts, ids = [], [], [], [], [], []
    for s in samples:
        crop = crop_for(s.mask, size, crop_side)
        cand_pts = np.column_stack(np.nonzero(s.candidates)[::-1])
        grey, m, c = preprocess(s.seg, s.mask, cand_pts, crop)
        left, right = crop.to_net(np.array([s.left, s.right], dtype=float))
        radius = max(min_radius, round(grasp_radius_px * crop.scale))
        segs.append(grey)
        masks.append(m)
        cands.append(c)
        grasps.append(grasp_map((size, size), [tuple(left), tuple(right)],
                                radius_px=radius).astype(np.float32))
        pts.append([*crop.to_unit(np.asarray(s.left, dtype=float)),
                    *crop.to_unit(np.asarray(s.right, dtype=float))])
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


def offsets_to_points(points: torch.Tensor, size: int, *, rounded: bool = False
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, 4) normalised pairs → (dx, dy), each (B, 2, S, S): every network pixel's offset
    from the left and the right point (`Crop.to_net` of the points; ``rounded``: from the
    pixel each point falls in). What drawing a disc or a bump at each point starts from."""
    px = points.view(-1, 2, 2) * size - 0.5
    if rounded:
        px = torch.round(px)
    grid = torch.arange(size, dtype=points.dtype, device=points.device)
    dx = grid.view(1, 1, 1, size) - px[..., 0].view(-1, 2, 1, 1)
    dy = grid.view(1, 1, size, 1) - px[..., 1].view(-1, 2, 1, 1)
    return dx, dy


def flip_points(points: torch.Tensor, hflip: torch.Tensor, vflip: torch.Tensor) -> torch.Tensor:
    """Actions (B, 4) under per-sample flips. Horizontal: x → 1 − x and left ↔ right (the left
    point stays the left arm's). Vertical: y → 1 − y. Each flip is its own inverse."""
    xl, yl, xr, yr = points.unbind(1)
    h = hflip
    p = torch.stack([torch.where(h, 1 - xr, xl), torch.where(h, yr, yl),
                     torch.where(h, 1 - xl, xr), torch.where(h, yl, yr)], dim=1)
    p[:, 1] = torch.where(vflip, 1 - p[:, 1], p[:, 1])
    p[:, 3] = torch.where(vflip, 1 - p[:, 3], p[:, 3])
    return p


def flip_images(x: torch.Tensor, hflip: torch.Tensor, vflip: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) under per-sample flips."""
    x = torch.where(hflip[:, None, None, None], x.flip(-1), x)
    return torch.where(vflip[:, None, None, None], x.flip(-2), x)


def flip_batch(batch: dict[str, torch.Tensor], hflip: torch.Tensor,
               vflip: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-sample flips of a training batch: its images and its actions."""
    out = {k: flip_images(batch[k], hflip, vflip) for k in ("seg", "candidates", "grasp", "mask")}
    out["points"] = flip_points(batch["points"], hflip, vflip)
    return out
