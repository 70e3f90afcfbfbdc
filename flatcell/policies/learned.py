"""A trained PN + AN checkpoint as a Policy: PN → I_grasp*, AN → a, optionally snapped.

Snapping puts each predicted point on the nearest candidate of its arm's side, so the
action is always one a demonstrator could have chosen (and always on the fabric).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from flatcell.cell import Action
from flatcell.learning.data import preprocess
from flatcell.learning.train import load_checkpoint
from flatcell.perception import Perception
from flatcell.policies import Policy
from flatcell.vision.maps import candidate_map


class LearnedPolicy(Policy):
    def __init__(self, checkpoint: Path, *, name: str = "learned", version: str = "0",
                 snap: bool = True, device: str = "cpu") -> None:
        self.name = name
        self.version = version
        self.snap = snap
        self.device = device
        self.pn, self.an, self.cfg = load_checkpoint(checkpoint, device)

    @torch.no_grad()
    def predict(self, seen: Perception) -> tuple[np.ndarray, np.ndarray]:
        """(a in source pixels [x_l, y_l, x_r, y_r], I_grasp* at the network's size)."""
        seg = seen.segmentation
        src = seg.mask.shape[0]
        cmap = candidate_map(seg.mask.shape, seen.candidates.all)
        grey, mask, cands = preprocess(seg.seg, seg.mask, cmap, self.cfg.image_size)
        t = lambda a: torch.from_numpy(a)[None, None].to(self.device)  # noqa: E731
        grasp = self.pn(t(grey), t(cands))
        a = self.an(t(grey), grasp, t(mask))[0].cpu().numpy()
        return a * (src - 1), grasp[0, 0].cpu().numpy()

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        a, self.last_map = self.predict(seen)
        left, right = a[:2], a[2:]
        if self.snap:
            c = seen.candidates
            left = c.left[np.argmin(np.linalg.norm(c.left - left, axis=1))]
            right = c.right[np.argmin(np.linalg.norm(c.right - right, axis=1))]
        return Action(left=(float(left[0]), float(left[1])), right=(float(right[0]), float(right[1])))
