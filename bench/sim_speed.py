"""Simulator speed: steps/s and real-time factor, render time, wall time per reset and per
operation, against a naive configuration in the same run (dt 2 ms, a fixed 1 s settle, pads
flown through the air with the physics running)."""

from __future__ import annotations

import time
from typing import Any

import mujoco
import numpy as np

from flatcell.cell import Action
from flatcell.perception import perceive
from sim.cell import OperationConfig, SimCell
from sim.scene import SceneConfig


def _stats(xs: list[float]) -> dict[str, float]:
    return {"median": round(float(np.median(xs)), 3), "p90": round(float(np.percentile(xs, 90)), 3),
            "n": len(xs)}


def _steps_per_s(cell: SimCell, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(cell.model, cell.data)
    return n / (time.perf_counter() - t)


def measure(cell: SimCell, seeds: int) -> dict[str, Any]:
    dt = cell.model.opt.timestep
    resets, ops, renders = [], [], []
    for seed in range(seeds):
        t = time.perf_counter()
        obs = cell.reset(seed)
        resets.append(time.perf_counter() - t)
        c = perceive(obs.image, full_area_px=cell.full_area_px).candidates
        rng = np.random.default_rng(seed)
        action = Action.from_array(np.concatenate([c.left[rng.integers(len(c.left))],
                                                   c.right[rng.integers(len(c.right))]]))
        t = time.perf_counter()
        cell.execute(action)
        ops.append(time.perf_counter() - t)
        t = time.perf_counter()
        cell.render()
        renders.append((time.perf_counter() - t) * 1000)
    cell.reset(0)
    crumpled = _steps_per_s(cell, 200)
    mujoco.mj_resetData(cell.model, cell.data)
    cell.home()
    flat = _steps_per_s(cell, 200)
    return {"timestep_s": dt,
            "steps_per_s": {"flat": round(flat), "crumpled": round(crumpled)},
            "real_time_factor": {"flat": round(flat * dt, 2), "crumpled": round(crumpled * dt, 2)},
            "render_ms": _stats(renders), "reset_s": _stats(resets), "operation_s": _stats(ops)}


def run(quick: bool = False) -> dict[str, Any]:
    seeds = 3 if quick else 20
    tuned = SimCell("I")
    naive = SimCell("I", scene=SceneConfig(timestep=0.002),
                    operation=OperationConfig(settle_min_s=1.0, settle_max_s=1.0,
                                              simulate_approach=True))
    grid = tuned.scene_config.grid
    out: dict[str, Any] = {"bench": "sim", "cloth_grid": f"{grid}x{grid}",
                           "self_collision": True, "arms": "two VS-087, IK every control step",
                           "tuned": measure(tuned, seeds),
                           "naive": measure(naive, max(3, seeds // 4))}
    out["speedup_operation_median"] = round(out["naive"]["operation_s"]["median"]
                                            / out["tuned"]["operation_s"]["median"], 2)
    tuned.close()
    naive.close()
    return out
