"""PN + AN on this CPU: decision latency at 256×256, batch 1, 2 threads (target ≤ 30 ms), and
training throughput (samples/s) for PN and AN at 128² and 256²."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from flatcell.learning.losses import action_loss, proposal_loss
from flatcell.learning.networks import ActionNet, ProposalNet


def _latency(size: int, fusion: str, reps: int) -> dict[str, float]:
    pn, an = ProposalNet(width=16).eval(), ActionNet(image_size=size, fusion=fusion).eval()  # type: ignore[arg-type]
    x = torch.rand(1, 1, size, size)
    c = (torch.rand(1, 1, size, size) > 0.99).float()
    m = (x > 0.3).float()
    times = []
    with torch.inference_mode():
        for i in range(reps + 3):
            t = time.perf_counter()
            an(x, pn(x, c), m)
            if i >= 3:  # warm-up
                times.append((time.perf_counter() - t) * 1000)
    return {"median_ms": round(float(np.median(times)), 1),
            "p90_ms": round(float(np.percentile(times, 90)), 1)}


def _train_rate(size: int, batches: int) -> dict[str, float]:
    pn, an = ProposalNet(width=16), ActionNet(image_size=size)
    opt_p, opt_a = torch.optim.Adam(pn.parameters()), torch.optim.Adam(an.parameters())
    out = {}
    for name, batch in (("pn", 16), ("an", 16)):
        x = torch.rand(batch, 1, size, size)
        c = (torch.rand(batch, 1, size, size) > 0.99).float()
        g = (torch.rand(batch, 1, size, size) > 0.995).float()
        pts = torch.rand(batch, 4)
        t = time.perf_counter()
        for _ in range(batches):
            if name == "pn":
                loss = proposal_loss(pn(x, c), g)
                opt_p.zero_grad()
            else:
                loss = action_loss(an(x, g, (x > 0.3).float()), pts, use_projection=True)
                opt_a.zero_grad()
            loss.backward()
            (opt_p if name == "pn" else opt_a).step()
        out[f"{name}_samples_per_s"] = round(batch * batches / (time.perf_counter() - t), 1)
    return out


def run(quick: bool = False) -> dict[str, Any]:
    torch.set_num_threads(2)
    reps = 5 if quick else 30
    return {
        "bench": "policy", "threads": torch.get_num_threads(),
        "decision_256": {"attention": _latency(256, "attention", reps),
                         "gating": _latency(256, "gating", reps)},
        "decision_128": {"attention": _latency(128, "attention", reps)},
        "training_128": _train_rate(128, 2 if quick else 6),
        "training_256": _train_rate(256, 1 if quick else 3),
        "target_ms": 30,
    }
