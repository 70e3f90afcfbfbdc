"""Calibration of the task itself: is the simulated regime the paper's, and how much harder
are the starts beyond it?

Per start (each tier on the paper's square, and the buckles on each other cut piece), over 30
seeds: initial coverage (median, range), one-operation success (coverage ≥ 95% after one
press-and-pull) of a random candidate pair and of the oracle, and what a start and an oracle
label cost. The regime is the paper's when random is poor (≤ 30%) and the oracle strong
(≥ 85%) on the default start (buckles, square).

``--quick`` (a smoke run): 1 seed, on the default start only.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from flatcell.cell import SUCCESS_COVERAGE, Action
from flatcell.perception import perceive
from sim.cell import SimCell
from sim.oracle import Oracle
from sim.shapes import SHAPES
from sim.states import TIERS

# Each tier on the square, then the buckles on every other piece.
STARTS = [(tier, "square") for tier in TIERS] + [("buckles", s) for s in SHAPES[1:]]
QUICK_STARTS = [("buckles", "square")]


def start_figures(cell: SimCell, oracle: Oracle, tier: str, shape: str,
                  seeds: int) -> dict[str, Any]:
    init, rand, orc, tries, reset_s, label_s = [], [], [], [], [], []
    for seed in range(seeds):
        t = time.perf_counter()
        obs = cell.reset(seed, "I", tier, shape=shape)
        reset_s.append(time.perf_counter() - t)
        seen = perceive(obs.image, full_area_px=cell.full_area_px)
        init.append(seen.coverage)
        state = cell.save_state()
        rng = np.random.default_rng(10_000 + seed)
        c = seen.candidates
        action = Action.from_array(np.concatenate([c.left[rng.integers(len(c.left))],
                                                   c.right[rng.integers(len(c.right))]]))
        ok = cell.execute(action).ok
        rand.append(oracle.coverage(cell.observe()) if ok else seen.coverage)
        cell.restore_state(state)
        choice = oracle.choose(cell.observe())
        label_s.append(reset_s[-1] + choice.seconds)  # what one oracle label costs
        orc.append(choice.coverage_after)
        tries.append(choice.tries)
    return {
        "tier": tier, "shape": shape, "seeds": seeds, "full_area_px": cell.full_area_px,
        "initial_coverage": {"median": round(float(np.median(init)), 3),
                             "min": round(float(np.min(init)), 3),
                             "max": round(float(np.max(init)), 3)},
        "random_one_op_success": round(float(np.mean(np.array(rand) >= SUCCESS_COVERAGE)), 3),
        "oracle_one_op_success": round(float(np.mean(np.array(orc) >= SUCCESS_COVERAGE)), 3),
        "oracle_median_tries": float(np.median(tries)),
        "random_median_coverage_after": round(float(np.median(rand)), 3),
        "oracle_median_coverage_after": round(float(np.median(orc)), 3),
        "reset_s": {"mean": round(float(np.mean(reset_s)), 2)},
        "oracle_label_s": {"mean": round(float(np.mean(label_s)), 2),
                           "median": round(float(np.median(label_s)), 2)},
        "oracle_labels_per_30_min": int(1800 / float(np.mean(label_s))),
    }


def run(quick: bool = False) -> dict[str, Any]:
    seeds = 1 if quick else 30
    plan = QUICK_STARTS if quick else STARTS
    cell = SimCell("I")
    oracle = Oracle(cell)
    t0 = time.perf_counter()
    starts = [start_figures(cell, oracle, tier, shape, seeds) for tier, shape in plan]
    cell.close()
    return {"bench": "task", "fabric": "I", "starts": starts,
            "wall_s": round(time.perf_counter() - t0, 1)}
