"""Where imitation loses to the oracle it learned from: the gap, part by part, on held-out starts.

For each held-out simulated start (seeds no labelling job uses): the oracle's label and what
executing it gives (the ceiling of imitation on this data), then each checkpoint's decision
variants from the same start — the AN's raw points, the AN snapped to candidates, the PN map
alone (the authors' fallback) — each executed once: one-operation success, the coverage after,
and how far each point lands from the label (pixels and candidate spacings).

Checkpoints: the shipped policies (models/), plus any named in
``FLATCELL_BENCH_CHECKPOINTS`` as ``name=path,name=path``; ``FLATCELL_BENCH_VARIANTS``
(comma-separated names of ``VARIANTS``) runs only those decisions.

``--quick`` (a smoke run): one start, the first and the last shipped policy (one without a
critic, one with), ``QUICK_VARIANTS`` each run once, on the first of the two that has that
decision (the critic's on the one with a critic), torch on one thread.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flatcell.cell import SUCCESS_COVERAGE, Action
from flatcell.config import default
from flatcell.learning.train import checkpoint_blob
from flatcell.perception import perceive
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED
from sim.cell import SimCell
from sim.oracle import Oracle

HELD_OUT_SEED = 60_000  # Table 1's held-out starts: no labelling or evaluation job uses them
SPACING_PX = default("candidate_spacing_px")
VARIANTS: dict[str, dict[str, Any]] = {
    "an_raw": {"decision": "an", "snap": False},
    "an_snapped": {"decision": "an", "snap": True},
    "pn_alone": {"decision": "pn"},
    "an_raw_tta": {"decision": "an", "snap": False, "tta": True},
    "an_snapped_tta": {"decision": "an", "snap": True, "tta": True},
    "pn_alone_tta": {"decision": "pn", "tta": True},
    # RL checkpoints only (they carry a critic): the critic picks among the AN's pair, the
    # PN-map pair and the PN map's top-k pairs.
    "critic_k4": {"decision": "critic", "top_k": 4},
    "critic_k8": {"decision": "critic", "top_k": 8},
    "critic_k16": {"decision": "critic", "top_k": 16},
}


# --quick: one of each decision, each run once, on the first of its checkpoints that has it.
QUICK_VARIANTS = ["an_raw", "an_snapped", "pn_alone", "critic_k8"]


def checkpoints() -> dict[str, Path]:
    found = {f"learned/{s.name}@{s.version}": s.path for s in SHIPPED if s.path.exists()}
    for item in filter(None, os.environ.get("FLATCELL_BENCH_CHECKPOINTS", "").split(",")):
        name, _, path = item.partition("=")
        found[name] = Path(path)
    return found


def has_critic(path: Path) -> bool:
    return "critic" in checkpoint_blob(path)


def _summary(after: list[float], dist: list[float]) -> dict[str, float]:
    d = np.array(dist) if dist else np.zeros(1)
    return {"one_op_success": round(float(np.mean(np.array(after) >= SUCCESS_COVERAGE)), 3),
            "median_coverage_after": round(float(np.median(after)), 3),
            "point_error_px_median": round(float(np.median(d)), 1),
            "point_error_px_mean": round(float(np.mean(d)), 1),
            "point_error_spacings_median": round(float(np.median(d)) / SPACING_PX, 2)}


def run(quick: bool = False, n: int | None = None) -> dict[str, Any]:
    n = n or (1 if quick else 50)
    seeds = list(range(HELD_OUT_SEED, HELD_OUT_SEED + n))
    nets = checkpoints()
    if quick:  # the first and the last shipped policy: one without a critic, one with
        names = list(nets)
        nets = {k: nets[k] for k in dict.fromkeys([names[0], names[-1]])}
        torch.set_num_threads(1)  # a smoke run shares the machine (the figures are no times)
    asked = [v for v in os.environ.get("FLATCELL_BENCH_VARIANTS", "").split(",") if v]
    once = quick and not asked  # QUICK_VARIANTS: each decision on one checkpoint
    wanted = asked or (QUICK_VARIANTS if quick else [])
    variants = {v: o for v, o in VARIANTS.items() if not wanted or v in wanted}
    policies: dict[tuple[str, str], LearnedPolicy] = {}
    for name, path in nets.items():
        critic = has_critic(path)  # read once per checkpoint, not per variant
        for v, opts in variants.items():
            if (opts["decision"] != "critic" or critic) and not (
                    once and any(v == done for _, done in policies)):
                policies[(name, v)] = LearnedPolicy(path, avoid_repeats=False, **opts)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as lib:
        cell = SimCell("I", library=Path(lib))  # a seed's second reset is the same state
        oracle = Oracle(cell, spacing_px=SPACING_PX)
        label_after: list[float] = []
        after: dict[tuple[str, str], list[float]] = {k: [] for k in policies}
        dist: dict[tuple[str, str], list[float]] = {k: [] for k in policies}
        for seed in seeds:
            obs = cell.reset(seed)
            seen = perceive(obs.image, full_area_px=cell.full_area_px)
            choice = oracle.choose(obs)
            label = choice.action.as_array()
            label_after.append(choice.coverage_after)
            for key, policy in policies.items():
                obs = cell.reset(seed)
                action = policy.act(seen, np.random.default_rng(seed)).as_array()
                err = np.linalg.norm((action - label).reshape(2, 2), axis=1)
                dist[key].extend(err.tolist())
                ok = cell.execute(Action.from_array(action)).ok
                after[key].append(oracle.coverage(cell.observe()) if ok else seen.coverage)
        cell.close()
    out: dict[str, Any] = {
        "bench": "imitation", "seeds": f"{seeds[0]}-{seeds[-1]}", "trials": n,
        "label_executed": {"one_op_success": round(float(np.mean(
            np.array(label_after) >= SUCCESS_COVERAGE)), 3),
            "median_coverage_after": round(float(np.median(label_after)), 3)},
        "checkpoints": {},
    }
    for name, variant in policies:
        out["checkpoints"].setdefault(name, {})[variant] = _summary(after[(name, variant)],
                                                                    dist[(name, variant)])
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out
