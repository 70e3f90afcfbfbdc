"""`flatcell bench perception`: segmentation against the simulator's true cloth mask, old
pipeline (white on black) and new (the background model), on every appearance set; and the
confidence check on deliberately bad frames and on good ones.

Per set, for each seed of the stored Table 2 list: the start as that set draws it. IoU of each
pipeline's mask with the true mask (the cloth's projected triangles, with the picture's
calibration error). Good frames: the starts (a refusal there is a wrong one). Bad frames, made
from each start: the cloth moved half out of view, the empty table, and an arm reaching over
the cloth (the top camera otherwise never sees the arms). A frame whose perception raises
NoFabricError counts as refused too: nothing is acted on. FLATCELL_BENCH_SEEDS: seeds per set
(default 50; ``--quick``, a smoke run: 1).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from flatcell.appearances import APPEARANCE_SETS
from flatcell.episode import Seeing
from flatcell.perception import Perception, PerceptionSettings, perceive
from flatcell.vision.segment import NoFabricError, mask_iou

TABLE2_FIRST_SEED = 5000  # the stored table2 list is 5000–5049 (flatcell/seedlists.py)


def _refused(see: Seeing, obs: Any, last: Perception | None = None) -> bool:
    try:
        return see(obs, last).refusal is not None
    except NoFabricError:
        return True


def run(*, quick: bool = False, seeds: int = 50) -> dict[str, Any]:
    from dataclasses import replace

    from flatcell.config import get_settings
    from flatcell.storage import Store
    from sim.cell import SimCell

    n = 1 if quick else int(os.environ.get("FLATCELL_BENCH_SEEDS", str(seeds)))
    cell = SimCell(library=Store(get_settings().data_dir).sim_library)  # starts kept
    see = Seeing()
    out: dict[str, Any] = {"seeds": n}
    t0 = time.perf_counter()
    for name in APPEARANCE_SETS:
        iou_old, iou_new, good_refused = [], [], 0
        bad = {"half_out_of_view": 0, "empty_table": 0, "arm_over_cloth": 0}
        for seed in range(TABLE2_FIRST_SEED, TABLE2_FIRST_SEED + n):
            obs = cell.reset(seed, appearance=name)
            truth = cell.true_mask()
            try:
                iou_old.append(mask_iou(perceive(obs.image, full_area_px=obs.full_area_px)
                                    .segmentation.mask, truth))
            except NoFabricError:
                iou_old.append(0.0)
            if obs.background is not None:
                try:
                    iou_new.append(mask_iou(see(obs, None).segmentation.mask, truth))
                except NoFabricError:
                    iou_new.append(0.0)
            good_refused += _refused(see, obs)
            state = cell.snapshot()
            bad["empty_table"] += _refused(see, replace(obs, image=cell.render(cloth=False)))
            centre = cell.cloth().mean(axis=0)
            cell.arms.place_pad("left", centre + np.array([0.02, 0.0, 0.12]))
            cell.forward()
            bad["arm_over_cloth"] += _refused(see, replace(obs, image=cell.render(arms=True)))
            cell.restore(state)
            shifted = cell.cloth() + np.array([0.33, 0.0, 0.0])
            moved = cell.reset_to(shifted, settle_s=0.1)
            bad["half_out_of_view"] += _refused(see, replace(moved, background=obs.background))
        row: dict[str, Any] = {
            "iou_white_on_black_mean": round(float(np.mean(iou_old)), 3),
            "iou_white_on_black_min": round(float(np.min(iou_old)), 3),
            "good_frames": n, "good_refused": good_refused,
            "bad_frames": 3 * n, "bad_refused": sum(bad.values()),
            **{f"bad_{k}_refused": v for k, v in bad.items()}}
        if iou_new:
            row |= {"iou_background_mean": round(float(np.mean(iou_new)), 3),
                    "iou_background_min": round(float(np.min(iou_new)), 3)}
        out[name] = row
    out["seconds"] = round(time.perf_counter() - t0, 1)
    out["trust"] = {k: v for k, v in vars(PerceptionSettings().trust).items()}
    return out
