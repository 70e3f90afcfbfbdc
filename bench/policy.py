"""PN + AN on this CPU, batch 1, 2 threads.

- The shipped policy's whole decision from a 256×256 camera image (a simulated render):
  perception (segmentation, candidates), crop, the networks its decision needs (the PN alone
  for `decision=pn`), the choice of points. Target: median ≤ 30 ms. Its parts beside it.
- Beside it, in the same run, the paper-size networks on the whole 256² image (attention and
  the authors' gating fusion), and the networks alone at each input size with their training
  throughput (samples/s, PN and AN), the cost side of the README's table.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from flatcell.learning.losses import action_loss, proposal_loss
from flatcell.learning.networks import ActionNet, Fusion, ProposalNet
from flatcell.perception import perceive
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED


def _times_ms(fn: Callable[[], object], reps: int, warmup: int = 3) -> dict[str, float]:
    times = []
    for i in range(reps + warmup):
        t = time.perf_counter()
        fn()
        if i >= warmup:
            times.append((time.perf_counter() - t) * 1000)
    return {"median_ms": round(float(np.median(times)), 1),
            "p90_ms": round(float(np.percentile(times, 90)), 1)}


def _networks(size: int, fusion: Fusion, reps: int, warmup: int) -> dict[str, float]:
    # Module.to takes memory_format; torch's overloads do not list it.
    pn = ProposalNet(width=16).eval().to(
        memory_format=torch.channels_last)  # type: ignore[call-overload]
    an = ActionNet(image_size=size, fusion=fusion).eval().to(
        memory_format=torch.channels_last)  # type: ignore[call-overload]
    x = torch.rand(1, 1, size, size).to(memory_format=torch.channels_last)
    c = (torch.rand(1, 1, size, size) > 0.99).float()
    m = (x > 0.3).float()

    @torch.inference_mode()
    def decide() -> None:
        an(x, pn(x, c), m)

    return _times_ms(decide, reps, warmup)


def _train_rate(size: int, batches: int) -> dict[str, float]:
    pn, an = ProposalNet(width=16), ActionNet(image_size=size)
    opt_p, opt_a = torch.optim.Adam(pn.parameters()), torch.optim.Adam(an.parameters())
    out = {}
    batch = 32
    x = torch.rand(batch, 1, size, size)
    c = (torch.rand(batch, 1, size, size) > 0.99).float()
    g = (torch.rand(batch, 1, size, size) > 0.995).float()
    pts = torch.rand(batch, 4)
    for name, opt in (("pn", opt_p), ("an", opt_a)):
        t = time.perf_counter()
        for _ in range(batches):
            loss = (proposal_loss(pn(x, c), g) if name == "pn"
                    else action_loss(an(x, g, (x > 0.3).float()), pts, use_projection=True))
            opt.zero_grad()
            loss.backward()
            opt.step()
        out[f"{name}_samples_per_s"] = round(batch * batches / (time.perf_counter() - t), 1)
    return out


def _camera_image() -> np.ndarray:
    from sim.cell import SimCell

    cell = SimCell("I")
    try:
        return cell.reset(5000).image  # the first Table 2 start
    finally:
        cell.close()


def _shipped(image: np.ndarray, reps: int, warmup: int) -> dict[str, Any]:
    found = [s for s in SHIPPED if s.path.exists()]
    if not found:
        return {}
    policy = LearnedPolicy(found[0].path, avoid_repeats=False)
    cfg = policy.cfg
    rng = np.random.default_rng(0)
    seen = perceive(image, full_area_px=16384)
    return {"policy": found[0].policy_name, "image_size": cfg.image_size,
            "crop_side": cfg.crop_side, "decision": policy.decision,
            "whole": _times_ms(lambda: policy.act(perceive(image, full_area_px=16384), rng), reps,
                               warmup),
            "perception": _times_ms(lambda: perceive(image, full_area_px=16384), reps, warmup),
            "pn_and_an": _times_ms(lambda: policy.predict(seen), reps, warmup),
            "pn_only": _times_ms(lambda: policy.predict(seen, action=False), reps, warmup)}


def run(quick: bool = False) -> dict[str, Any]:
    """``quick`` (a smoke run): 3 repetitions after one warm-up (not 50 after 3), the 64-px
    networks and the paper's attention network only, one training batch, no training at 256 px,
    on one thread (a smoke run shares the machine: two threads' spin-waits on two busy cores
    cost several times the work)."""
    torch.set_num_threads(1 if quick else 2)
    reps, warmup = (3, 1) if quick else (50, 3)
    shipped = _shipped(_camera_image(), reps, warmup)
    sizes = (64,) if quick else (64, 96, 128)
    fusions: tuple[Fusion, ...] = ("attention",) if quick else ("attention", "gating")
    return {
        "bench": "policy", "threads": torch.get_num_threads(),
        "shipped_decision_median_ms": shipped["whole"]["median_ms"] if shipped else None,
        "shipped": shipped,
        "paper_256": {f: _networks(256, f, reps, warmup) for f in fusions},
        "networks_by_size": {str(s): {**_networks(s, "attention", reps, warmup),
                                      **_train_rate(s, 1 if quick else 6)} for s in sizes},
        "training_256": None if quick else _train_rate(256, 2),
        "target_ms": 30,
    }
