"""Imitation learning: PN, then AN on PN's maps (paper §4.1–4.2).

PN: Adam 5e-4, 0.3·Dice + 0.7·BCE, LR halved on a 6-epoch plateau. AN: Adam 1e-4, MSE alone
for the first ``proj_from_epoch − 1`` epochs, then 0.9·MSE + 0.1·L_proj (λ_outside 1.5,
λ_inside 1, λ_order 1). Random horizontal (left ↔ right swapped) and vertical flips. The paper's
schedule is 200 + 150 epochs at 256²; on this CPU the resolution, width and epochs are settings
(`--device cuda` runs the paper's schedule unchanged where there is a GPU).
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from flatcell.errors import Unreadable, first_line
from flatcell.learning import CHECKPOINT_FORMAT
from flatcell.learning.data import Arrays, flip_batch
from flatcell.learning.losses import ProjectionWeights, action_loss, proposal_loss
from flatcell.learning.networks import ActionNet, Fusion, ProposalNet


@dataclass(frozen=True)
class TrainConfig:
    image_size: int = 128
    crop_side: int | None = None  # crop ≥ this many source px around the fabric; None: whole image
    min_grasp_radius: int = 1  # the PN's target discs are at least this wide, in network px
    pn_width: int = 16
    an_widths: tuple[int, ...] = (32, 64, 128, 256)
    fusion: Fusion = "attention"
    pn_epochs: int = 200
    an_epochs: int = 150
    proj_from_epoch: int = 31  # the projection loss joins the MSE from this epoch on
    use_projection: bool = True
    pn_batch: int = 64
    an_batch: int = 32
    pn_lr: float = 5e-4
    an_lr: float = 1e-4
    val_fraction: float = 0.1
    augment: bool = True  # random horizontal (left ↔ right swapped) and vertical flips
    input_norm: str = "none"  # or "canonical": flatcell.learning.data.canonical (varied pictures)
    seed: int = 0
    device: str = "cpu"
    threads: int = 2
    weights: dict = field(default_factory=lambda: asdict(ProjectionWeights()))


Curve = dict[str, list[float]]
Progress = Callable[[str, int, int, dict[str, float]], None]


def _batches(n: int, size: int, rng: np.random.Generator) -> list[np.ndarray]:
    order = rng.permutation(n)
    return [order[i:i + size] for i in range(0, n, size)]


def _augment(batch: dict[str, torch.Tensor], gen: torch.Generator,
             on: bool = True) -> dict[str, torch.Tensor]:
    if not on:
        return batch
    n = batch["points"].shape[0]
    h = torch.rand(n, generator=gen) < 0.5
    v = torch.rand(n, generator=gen) < 0.5
    return flip_batch(batch, h, v)


def _fit_epoch(net: torch.nn.Module, opt: torch.optim.Optimizer, data: dict[str, torch.Tensor],
               batch: int, rng: np.random.Generator, gen: torch.Generator, augment: bool,
               loss_of: Callable[[dict[str, torch.Tensor]], torch.Tensor]) -> float:
    """One pass over shuffled, augmented batches; returns the mean training loss."""
    net.train()
    losses = []
    for idx in _batches(len(data["points"]), batch, rng):
        loss = loss_of(_augment({k: v[idx] for k, v in data.items()}, gen, augment))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    net.eval()
    return float(np.mean(losses))


def train_pn(train: Arrays, val: Arrays, cfg: TrainConfig,
             progress: Progress | None = None) -> tuple[ProposalNet, Curve]:
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = ProposalNet(in_channels=1, width=cfg.pn_width).to(cfg.device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.pn_lr)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=6)
    tr, va = train.tensors(cfg.device), val.tensors(cfg.device)
    curve: Curve = {"train_loss": [], "val_loss": []}
    for epoch in range(1, cfg.pn_epochs + 1):
        train_loss = _fit_epoch(net, opt, tr, cfg.pn_batch, rng, gen, cfg.augment,
                                lambda b: proposal_loss(net(b["seg"], b["candidates"]), b["grasp"]))
        with torch.no_grad():
            val_loss = float(proposal_loss(net(va["seg"], va["candidates"]), va["grasp"]))
        sched.step(val_loss)
        curve["train_loss"].append(train_loss)
        curve["val_loss"].append(val_loss)
        if progress:
            progress("pn", epoch, cfg.pn_epochs, {k: v[-1] for k, v in curve.items()})
    return net, curve


@torch.no_grad()
def proposals(pn: ProposalNet, data: Arrays, device: str, batch: int = 64) -> torch.Tensor:
    pn.eval()
    t = data.tensors(device)
    return torch.cat([pn(t["seg"][i:i + batch], t["candidates"][i:i + batch])
                      for i in range(0, len(data), batch)])


def outside_fraction(pred: torch.Tensor, mask: torch.Tensor) -> float:
    """Table 1's measure: the share of images with at least one predicted point off the mask."""
    size = mask.shape[-1]
    px = (pred.clamp(0, 1) * size - 0.5).round().clamp(0, size - 1).long()  # Crop.from_unit
    n = torch.arange(len(pred))
    left = mask[n, 0, px[:, 1], px[:, 0]]
    right = mask[n, 0, px[:, 3], px[:, 2]]
    return float(((left < 0.5) | (right < 0.5)).float().mean())


def train_an(train: Arrays, val: Arrays, pn: ProposalNet, cfg: TrainConfig,
             progress: Progress | None = None) -> tuple[ActionNet, Curve]:
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed + 1)
    gen = torch.Generator().manual_seed(cfg.seed + 1)
    tr, va = train.tensors(cfg.device), val.tensors(cfg.device)
    tr["grasp"] = proposals(pn, train, cfg.device)  # AN learns from PN's maps, PN frozen
    va["grasp"] = proposals(pn, val, cfg.device)
    net = ActionNet(in_channels=2, widths=cfg.an_widths, image_size=cfg.image_size,
                    fusion=cfg.fusion).to(cfg.device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.an_lr)
    weights = ProjectionWeights(**cfg.weights)
    curve: Curve = {"train_loss": [], "val_loss": [], "val_mse": [], "val_outside": []}
    for epoch in range(1, cfg.an_epochs + 1):
        use_proj = cfg.use_projection and epoch >= cfg.proj_from_epoch

        def loss_of(b: dict[str, torch.Tensor], p: bool = use_proj) -> torch.Tensor:
            return action_loss(net(b["seg"], b["grasp"], b["mask"]), b["points"],
                               use_projection=p, w=weights)

        train_loss = _fit_epoch(net, opt, tr, cfg.an_batch, rng, gen, cfg.augment, loss_of)
        with torch.no_grad():
            pred = net(va["seg"], va["grasp"], va["mask"])
            curve["val_loss"].append(float(action_loss(pred, va["points"],
                                                       use_projection=use_proj, w=weights)))
            curve["val_mse"].append(float(torch.nn.functional.mse_loss(pred, va["points"])))
            curve["val_outside"].append(outside_fraction(pred, va["mask"]))
        curve["train_loss"].append(train_loss)
        if progress:
            progress("an", epoch, cfg.an_epochs, {k: v[-1] for k, v in curve.items()})
    return net, curve


@dataclass
class Trained:
    pn: ProposalNet
    an: ActionNet
    curves: dict[str, Curve]
    seconds: dict[str, float]
    samples: dict[str, int]


def train_both(train: Arrays, val: Arrays, cfg: TrainConfig,
               progress: Progress | None = None, pn: ProposalNet | None = None) -> Trained:
    """PN then AN; a given ``pn`` is used as it is (only the AN trains)."""
    torch.set_num_threads(cfg.threads)
    t0 = time.perf_counter()
    if pn is None:
        pn, pn_curve = train_pn(train, val, cfg, progress)
    else:
        pn_curve = {"train_loss": [], "val_loss": []}
    t1 = time.perf_counter()
    an, an_curve = train_an(train, val, pn, cfg, progress)
    t2 = time.perf_counter()
    return Trained(pn=pn, an=an, curves={"pn": pn_curve, "an": an_curve},
                   seconds={"pn": round(t1 - t0, 1), "an": round(t2 - t1, 1)},
                   samples={"train": len(train), "val": len(val)})


def save_checkpoint(path: Path, trained: Trained, cfg: TrainConfig) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"pn": trained.pn.state_dict(), "an": trained.an.state_dict(),
                "config": asdict(cfg), "format": CHECKPOINT_FORMAT}, path)


class Checkpoint(NamedTuple):
    pn: ProposalNet
    an: ActionNet
    cfg: TrainConfig
    policy: dict[str, Any]  # decision options it ships with (see flatcell.policies.learned)


def checkpoint_blob(path: Path, device: str = "cpu", *, name: str | None = None,
                    policy: bool = True) -> dict[str, Any]:
    """The checkpoint file's contents; a missing, truncated or foreign file is `Unreadable`,
    named by ``name`` (the policy, e.g. learned/rl@1) and never by its path on this disk.
    ``policy``: it must hold a policy's networks (an RL job's phase file holds a critic)."""
    what = f"checkpoint {name or path.name}"
    try:
        blob = torch.load(path, map_location=device, weights_only=True)
    except FileNotFoundError:
        raise Unreadable(f"{what} is missing from the data directory") from None
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, ValueError) as exc:
        reason = first_line(exc, 200) or type(exc).__name__
        raise Unreadable(f"{what} is unreadable ({reason}): the file is damaged or "
                         "not a flatcell checkpoint; register it again") from None
    if not isinstance(blob, dict) or (policy and not {"pn", "an", "config"} <= set(blob)):
        raise Unreadable(f"{what} is not a flatcell checkpoint (it has no PN, AN and config)")
    if blob.get("format", 1) > CHECKPOINT_FORMAT:
        raise Unreadable(f"{what} is format {blob['format']}, written by a newer flatcell; "
                         f"this one reads formats up to {CHECKPOINT_FORMAT}")
    return blob


def load_checkpoint(source: Path | dict[str, Any], device: str = "cpu", *,
                    name: str | None = None) -> Checkpoint:
    """A checkpoint as trained here or as shipped (half-precision weights load as float32),
    from its file or from its blob already read (`checkpoint_blob`)."""
    blob = source if isinstance(source, dict) else checkpoint_blob(source, device, name=name)
    cfg = TrainConfig(**{**blob["config"], "an_widths": tuple(blob["config"]["an_widths"]),
                         "device": device})
    pn = ProposalNet(in_channels=1, width=cfg.pn_width)
    an = ActionNet(in_channels=2, widths=cfg.an_widths, image_size=cfg.image_size,
                   fusion=cfg.fusion)
    pn.load_state_dict(blob["pn"])
    an.load_state_dict(blob["an"])
    return Checkpoint(pn.eval().to(device), an.eval().to(device), cfg, blob.get("policy", {}))
