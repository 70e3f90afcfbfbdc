"""A policy that keeps its decisions when the picture changes: distilled from a teacher that
sees the clean picture of the same state.

The simulator can show one cloth state twice: as the paper's clean render (white on black) and
with a varied appearance (sim/appearance.py). The teacher (a shipped policy) sees the clean
picture; the student — the teacher's own networks, PN, AN and critic, copied — sees the varied
one (segmented against its background model, its grey mapped by ``canonical``) and learns to
give the teacher's outputs: the PN map (MSE), the AN's action (MSE) and the critic's Q of the
pairs the decision chooses among (MSE). Both see the state through the teacher's crop, so
their outputs compare pixel for pixel; the decision is the teacher's (its shipped options).

The student's clean picture is one of its training pictures too (a share ``clean_share``), so
it keeps the teacher's clean behaviour.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flatcell.learning.critic import CriticEnsemble
from flatcell.learning.crop import Crop
from flatcell.learning.data import canonical, preprocess
from flatcell.perception import Perception

PAIRS = 10  # pairs per state whose Q the student learns (the decision's candidates)


@dataclass
class DistillArrays:
    seg: np.ndarray  # (N, 1, S, S) student input grey (canonical)
    mask: np.ndarray  # (N, 1, S, S)
    candidates: np.ndarray  # (N, 1, S, S)
    pn: np.ndarray  # (N, 1, S, S) the teacher's PN map on the clean picture
    an: np.ndarray  # (N, 4) the teacher's AN action, unit coordinates
    pairs: np.ndarray  # (N, PAIRS, 4) unit coordinates
    q: np.ndarray  # (N, PAIRS) the teacher's pessimistic Q (0 where no pair)
    has_pair: np.ndarray  # (N, PAIRS) bool
    state: np.ndarray  # (N,) which cloth state (for a split by state)

    def __len__(self) -> int:
        return len(self.an)

    def subset(self, idx: np.ndarray) -> DistillArrays:
        return DistillArrays(**{k: v[idx] for k, v in asdict(self).items()})

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **asdict(self))

    @classmethod
    def load(cls, *paths: Path) -> DistillArrays:
        parts = [part for part in (dict(np.load(p)) for p in paths) if len(part["state"])]
        if not parts:  # a part of no rows has no shapes to join
            raise ValueError(f"no distillation rows in {', '.join(p.name for p in paths)}: "
                             f"every start was skipped or flat; gather more seeds")
        offset, merged = 0, []
        for part in parts:  # states of different files are different states
            part["state"] = part["state"] + offset
            offset = int(part["state"].max()) + 1 if len(part["state"]) else offset
            merged.append(part)
        return cls(**{k: np.concatenate([m[k] for m in merged]) for k in merged[0]})


@dataclass(frozen=True)
class TeacherView:
    """What the teacher makes of one clean picture: its crop and outputs."""

    crop: Crop
    pn: np.ndarray
    an: np.ndarray
    pairs: np.ndarray  # (PAIRS, 4) unit
    q: np.ndarray
    has_pair: np.ndarray


def teacher_view(teacher: Any, clean: Perception) -> TeacherView:
    """The teacher's PN map, AN action and (with a critic) the Q of its decision's pairs."""
    pred = teacher.predict(clean)
    an = pred.crop.to_unit(pred.action_px.reshape(2, 2)).ravel()
    pairs = np.zeros((PAIRS, 4), np.float32)
    q = np.zeros(PAIRS, np.float32)
    has = np.zeros(PAIRS, bool)
    if teacher.critic is not None:
        teacher.reset()
        _, qs, cands = teacher.critic_choice(clean, pred)
        for i, (p, v) in enumerate(list(zip(cands, qs, strict=True))[:PAIRS]):
            pairs[i] = pred.crop.to_unit(p.reshape(2, 2)).ravel()
            q[i], has[i] = v, True
    return TeacherView(pred.crop, pred.pn_map.astype(np.float32), an.astype(np.float32), pairs,
                       q, has)


def sample_arrays(views: list[tuple[int, TeacherView, Perception]]) -> DistillArrays:
    """Student inputs (the varied perception through the teacher's crop) beside the teacher's
    outputs, one row per (state, varied picture)."""
    cols: dict[str, list] = {k: [] for k in DistillArrays.__dataclass_fields__}
    for state, view, seen in views:
        seg = seen.segmentation
        g, m, c = preprocess(seg.seg, seg.mask, seen.candidates.all, view.crop, norm="canonical")
        for k, v in (("seg", g[None]), ("mask", m[None]), ("candidates", c[None]),
                     ("pn", view.pn[None]), ("an", view.an), ("pairs", view.pairs),
                     ("q", view.q), ("has_pair", view.has_pair), ("state", state)):
            cols[k].append(v)
    return DistillArrays(**{k: np.stack(v) if v else np.zeros((0,)) for k, v in cols.items()})


@dataclass(frozen=True)
class DistillConfig:
    epochs: int = 6
    batch: int = 32
    lr: float = 1e-4
    pn_weight: float = 10.0  # the maps are small numbers: MSE × 10 weighs like the others
    an_weight: float = 1.0
    q_weight: float = 1.0
    val_fraction: float = 0.1
    seed: int = 0
    threads: int = 2
    critic: bool = True  # distil the critic too (RL teachers)
    print_aug: float = 0.0  # the share of each batch's rows given a random print (``overprint``)
    clean_repeats: int = 1  # each pass shows every clean row this many times (its weight)
    extra: dict = field(default_factory=dict)


Progress = Callable[[int, dict[str, float]], None]


def clean_rows(data: DistillArrays) -> np.ndarray:
    """Which rows are a state's clean picture: `sample_arrays` writes each state's rows in the
    order gathered, the clean one first (sim/distill.py `gather`)."""
    first = np.unique(data.state, return_index=True)[1]
    clean = np.zeros(len(data), bool)
    clean[first] = True
    return clean


def overprint(grey: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A photometric augmentation of one student input (S×S, canonical grey): the cloth as if
    printed with checks or stripes of a random period, angle and contrast (a printed colour is
    a factor on the light the cloth reflects, so the print multiplies the shading), mapped by
    ``canonical`` again. The state is the same, so the teacher's outputs still hold: the
    student learns that a print is not a wrinkle."""
    n = grey.shape[0]
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    angle = rng.uniform(0, np.pi)
    period = rng.uniform(0.08, 0.25) * n
    u = (xx * np.cos(angle) + yy * np.sin(angle)) / period + rng.uniform(0, 1)
    v = (-xx * np.sin(angle) + yy * np.cos(angle)) / period + rng.uniform(0, 1)
    if rng.random() < 0.5:
        on = (np.floor(u) + np.floor(v)) % 2 == 1
    else:
        on = (u % 1.0) < rng.uniform(0.3, 0.6)
    ratio = float(np.exp(rng.uniform(np.log(1.5), np.log(6.0))))
    albedo = np.where(on, 1.0, 1.0 / ratio).astype(np.float32)
    return canonical(grey * albedo, mask)


def _overprinted(batch: dict[str, torch.Tensor], share: float,
                 rng: np.random.Generator) -> dict[str, torch.Tensor]:
    if share <= 0:
        return batch
    rows = np.nonzero(rng.random(len(batch["seg"])) < share)[0]
    if not len(rows):
        return batch
    seg = batch["seg"].clone()
    for i in rows:
        seg[i, 0] = torch.from_numpy(overprint(seg[i, 0].numpy(), batch["mask"][i, 0].numpy(),
                                               rng))
    return {**batch, "seg": seg}


def _losses(pn: torch.nn.Module, an: torch.nn.Module, critic: CriticEnsemble | None,
            b: dict[str, torch.Tensor], cfg: DistillConfig) -> dict[str, torch.Tensor]:
    grasp = pn(b["seg"], b["candidates"])
    out = {"pn": torch.mean((grasp - b["pn"]) ** 2) * cfg.pn_weight}
    a = an(b["seg"], grasp, b["mask"])
    out["an"] = torch.mean((a - b["an"]) ** 2) * cfg.an_weight
    if critic is not None and bool(b["has_pair"].any()):
        n, k = b["has_pair"].shape
        rows = torch.arange(n).repeat_interleave(k)
        sel = b["has_pair"].reshape(-1)
        rows = rows[sel]
        acts = b["pairs"].reshape(-1, 4)[sel]
        # Each member's trunk once per state, its head once per pair (as rank_actions does).
        q = torch.stack([c.score(c.features(b["seg"], grasp.detach(), b["mask"])[rows], acts)
                         for c in critic.critics]).min(0).values
        out["q"] = torch.mean((q - b["q"].reshape(-1)[sel]) ** 2) * cfg.q_weight
    out["total"] = sum(out.values())  # type: ignore[assignment]
    return out


def distill(pn: torch.nn.Module, an: torch.nn.Module, critic: CriticEnsemble | None,
            data: DistillArrays, cfg: DistillConfig,
            progress: Progress | None = None) -> dict[str, Any]:
    """Fine-tune the student's networks in place; returns curves and the held-out losses (a
    tenth of the states held out)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    states = np.unique(data.state)
    held = set(rng.choice(states, size=max(1, int(len(states) * cfg.val_fraction)),
                          replace=False).tolist())
    is_val = np.array([s in held for s in data.state])
    train, val = data.subset(np.nonzero(~is_val)[0]), data.subset(np.nonzero(is_val)[0])
    t = {k: torch.from_numpy(np.asarray(getattr(train, k))) for k in
         ("seg", "mask", "candidates", "pn", "an", "pairs", "q", "has_pair")}
    v = {k: torch.from_numpy(np.asarray(getattr(val, k))) for k in t}
    nets = [pn, an] + ([critic] if critic is not None and cfg.critic else [])
    params = [p for net in nets for p in net.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    use_critic = critic if cfg.critic else None
    curves: dict[str, list[float]] = {}
    t0 = time.perf_counter()

    def evaluate() -> dict[str, float]:
        for net in nets:
            net.eval()
        with torch.no_grad():
            parts = [_losses(pn, an, use_critic, {k: x[i:i + 64] for k, x in v.items()}, cfg)
                     for i in range(0, len(val), 64)]
        return {f"val_{k}": float(np.mean([float(p[k]) for p in parts if k in p]))
                for k in parts[0]} if parts else {}

    # The clean rows repeated (``clean_repeats``): many varied pictures per state would
    # otherwise outweigh the clean one, and the student drift from the teacher's clean choices.
    rows = np.concatenate([np.arange(len(train))]
                          + [np.nonzero(clean_rows(train))[0]] * (cfg.clean_repeats - 1))
    for epoch in range(cfg.epochs):
        for net in nets:
            net.train()
        order = rows[rng.permutation(len(rows))]
        sums: dict[str, float] = {}
        for i in range(0, len(order), cfg.batch):
            idx = torch.from_numpy(order[i:i + cfg.batch])
            batch = _overprinted({k: x[idx] for k, x in t.items()}, cfg.print_aug, rng)
            losses = _losses(pn, an, use_critic, batch, cfg)
            opt.zero_grad()
            losses["total"].backward()
            opt.step()
            for k, x in losses.items():
                sums[k] = sums.get(k, 0.0) + float(x.detach()) * len(idx)
        row = {f"train_{k}": s / len(order) for k, s in sums.items()} | evaluate()
        for k, value in row.items():
            curves.setdefault(k, []).append(round(value, 6))
        if progress is not None:
            progress(epoch, row)
    for net in nets:
        net.eval()
    return {"curves": curves, "seconds": round(time.perf_counter() - t0, 1),
            "train_rows": len(train), "val_rows": len(val), "states": int(len(states)),
            "final": {k: c[-1] for k, c in curves.items()}}


