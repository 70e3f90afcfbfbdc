"""Distillation data from the simulator: each cloth state the teacher visits, seen clean by the
teacher and with varied appearances by the student (flatcell/learning/distill.py)."""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from flatcell.appearances import TRAINING, check_trainable
from flatcell.episode import Seeing
from flatcell.learning.distill import DistillArrays, TeacherView, sample_arrays, teacher_view
from flatcell.perception import Perception
from flatcell.policies.learned import LearnedPolicy
from flatcell.vision.segment import mask_iou
from sim.appearance import draw
from sim.cell import SimCell

MIN_IOU = 0.8  # a varied picture whose mask is this far from the clean one teaches nothing


def gather(teacher_path: Path, seeds: list[int], *, pictures: int, ops: int, out: Path,
           library: Path | None, appearance: str = TRAINING,
           say: Callable[[str], None] | None = None) -> dict:
    """For each seed: the start and the states after up to ``ops`` of the teacher's operations
    (on the clean cell), each seen by the teacher clean and by the student ``pictures`` times
    with ``appearance`` (plus once clean). Writes ``out`` (DistillArrays)."""
    check_trainable(appearance)
    torch.set_num_threads(1)
    teacher = LearnedPolicy(teacher_path)
    clean, varied = SimCell(library=library), SimCell(library=library)
    see = Seeing()
    rows: list[tuple[int, TeacherView, Perception]] = []
    state = skipped = 0
    t0 = time.perf_counter()
    for n, seed in enumerate(seeds):
        obs = clean.reset(seed)
        teacher.reset()
        rng = np.random.default_rng(seed)
        for op in range(ops + 1):
            seen = see(obs)
            if seen.coverage >= 0.95 or seen.refusal is not None:
                break
            view = teacher_view(teacher, seen)
            rows.append((state, view, seen))  # the clean picture, as the student sees it too
            snap = clean.snapshot()
            for k in range(pictures):
                varied.reset(seed, appearance=draw(appearance, (seed * 16 + op) * 16 + k))
                varied.restore(snap)
                other = see(varied.observe())  # no fabric found: refused, as a bad mask is
                if other.refusal is not None or mask_iou(other.segmentation.mask,
                                                     seen.segmentation.mask) < MIN_IOU:
                    skipped += 1
                    continue
                rows.append((state, view, other))
            state += 1
            if op == ops:
                break
            teacher.reset()
            outcome = clean.execute(teacher.act(seen, rng))
            if not outcome.ok:
                break
            obs = clean.observe()
        if say is not None and (n + 1) % 10 == 0:
            say(f"{out.name}: {n + 1}/{len(seeds)} seeds, {state} states, {len(rows)} rows, "
                f"{time.perf_counter() - t0:.0f} s")
    sample_arrays(rows).save(out)
    return {"seeds": len(seeds), "states": state, "rows": len(rows), "skipped": skipped,
            "seconds": round(time.perf_counter() - t0, 1)}


def _gather_part(args: tuple) -> dict:
    teacher_path, seeds, pictures, ops, out, library, appearance = args
    return gather(teacher_path, seeds, pictures=pictures, ops=ops, out=out, library=library,
                  appearance=appearance, say=print)


def gather_parallel(teacher_path: Path, seeds: list[int], *, pictures: int, ops: int,
                    out_dir: Path, library: Path | None, processes: int = 2,
                    appearance: str = TRAINING) -> tuple[list[Path], list[dict]]:
    """``gather`` over ``processes`` processes (seeds dealt round-robin), one file each; no
    more processes than seeds."""
    processes = max(1, min(processes, len(seeds)))
    parts = [(teacher_path, seeds[i::processes], pictures, ops, out_dir / f"part-{i}.npz",
              library, appearance) for i in range(processes)]
    with mp.get_context("spawn").Pool(processes) as pool:
        stats = pool.map(_gather_part, parts)
    return [p[4] for p in parts], stats


def load_parts(paths: list[Path]) -> DistillArrays:
    return DistillArrays.load(*paths)
