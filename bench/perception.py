"""`flatcell bench perception`: segmentation against the simulator's true cloth mask, old
pipeline (white on black) and new (the background model), on every appearance set; and the
confidence check on deliberately bad frames and on good ones.

Per set, for each seed of the stored Table 2 list: the start as that set draws it. IoU of each
pipeline's mask with the true mask (the cloth's projected triangles, with the picture's
calibration error). Good frames: the starts (a refusal there is a wrong one). Bad frames, made
from each start: the cloth moved half out of view, the empty table, and an arm reaching over
the cloth (the top camera otherwise never sees the arms). A frame with no fabric found is
refused too (the episode's Seeing says so): nothing is acted on. The cost of a set: the median
time to render one top-camera frame with it (three frames per start: MuJoCo's render, then the set's
exposure, noise, blur and vignetting) and to perceive it (the old pipeline; with the background
model where the set has one). The coverage gauge: the coverage the cell judges a start by
(perceived, over the flat area measured the same way) over its true coverage (the true
mask's area over the flat cloth's); a set whose gauge reads lower than the clean one's needs
more true coverage to count as flattened. FLATCELL_BENCH_SEEDS: seeds per set (default 50;
``--quick``, a smoke run: 1).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from flatcell.appearances import APPEARANCE_SETS
from flatcell.control.arms import Unreachable
from flatcell.episode import Seeing
from flatcell.perception import Perception, PerceptionSettings, perceive
from flatcell.vision.segment import NoFabricError, mask_iou

TABLE2_FIRST_SEED = 5000  # the stored table2 list is 5000–5049 (flatcell/seedlists.py)


def _refused(see: Seeing, obs: Any, last: Perception | None = None) -> bool:
    return see(obs, last).refusal is not None  # no fabric found is a refusal too


def _arm_over(cell: Any, centre: np.ndarray) -> None:
    """A pad 12 cm over the cloth's centre: the left arm's, or the right's where the left
    cannot reach (a start lying towards the right arm)."""
    for side, dx in (("left", 0.02), ("right", -0.02)):
        try:
            cell.arms.place_pad(side, centre + np.array([dx, 0.0, 0.12]))
        except Unreachable:
            continue
        cell.forward()
        return
    raise Unreachable(f"neither arm reaches 12 cm over the cloth's centre {centre.round(3)}")


def run(*, quick: bool = False, seeds: int = 50) -> dict[str, Any]:
    from dataclasses import replace

    from flatcell.config import get_settings
    from flatcell.storage import Store
    from sim.cell import SimCell

    n = 1 if quick else int(os.environ.get("FLATCELL_BENCH_SEEDS", str(seeds)))
    cell = SimCell(library=Store(get_settings().data_dir).sim_library)  # starts kept
    flat_true_px = float(cell.true_mask().sum())  # the flat cloth as made, truly
    see = Seeing()
    out: dict[str, Any] = {"seeds": n}
    t0 = time.perf_counter()
    for name in APPEARANCE_SETS:
        iou_old, iou_new, good_refused, gauge = [], [], 0, []
        render_ms: list[float] = []
        perceive_ms: list[float] = []
        bad = {"half_out_of_view": 0, "empty_table": 0, "arm_over_cloth": 0}
        for seed in range(TABLE2_FIRST_SEED, TABLE2_FIRST_SEED + n):
            obs = cell.reset(seed, appearance=name)
            truth = cell.true_mask()
            for _ in range(3):
                t = time.perf_counter()
                cell.render()
                render_ms.append(1000 * (time.perf_counter() - t))
            t = time.perf_counter()
            try:
                iou_old.append(mask_iou(perceive(obs.image, full_area_px=obs.full_area_px)
                                    .segmentation.mask, truth))
            except NoFabricError:
                iou_old.append(0.0)
            old_ms = 1000 * (time.perf_counter() - t)
            t = time.perf_counter()
            seen = see(obs, None)  # the pipeline the set uses; no fabric found: an empty mask
            perceive_ms.append(old_ms if obs.background is None
                               else 1000 * (time.perf_counter() - t))
            if obs.background is not None:
                iou_new.append(mask_iou(seen.segmentation.mask, truth))
            good_refused += seen.refusal is not None  # no fabric found is a refusal too
            if seen.refusal is None:  # the coverage the cell judges by, over the true one
                gauge.append(seen.coverage / (float(truth.sum()) / flat_true_px))
            state = cell.snapshot()
            bad["empty_table"] += _refused(see, replace(obs, image=cell.render(cloth=False)))
            _arm_over(cell, cell.cloth().mean(axis=0))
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
            **{f"bad_{k}_refused": v for k, v in bad.items()},
            "coverage_over_true_mean": round(float(np.mean(gauge)), 4) if gauge else None,
            "render_ms_median": round(float(np.median(render_ms)), 2),
            "perceive_ms_median": round(float(np.median(perceive_ms)), 2)}
        if iou_new:
            row |= {"iou_background_mean": round(float(np.mean(iou_new)), 3),
                    "iou_background_min": round(float(np.min(iou_new)), 3)}
        out[name] = row
    out["seconds"] = round(time.perf_counter() - t0, 1)
    out["trust"] = {k: v for k, v in vars(PerceptionSettings().trust).items()}
    return out
