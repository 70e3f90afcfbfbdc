"""Losses of paper §3.2: PN's α·Dice + β·BCE, AN's MSE and the projection loss L_proj."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


def dice_loss(pred: torch.Tensor, target: torch.Tensor, smooth: float = 1.0) -> torch.Tensor:
    """1 − Dice per image, averaged; smooth 1 as the authors' code."""
    p, t = pred.flatten(1), target.flatten(1)
    inter = (p * t).sum(1)
    return (1 - (2 * inter + smooth) / (p.sum(1) + t.sum(1) + smooth)).mean()


def proposal_loss(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.3,
                  beta: float = 0.7) -> torch.Tensor:
    return alpha * dice_loss(pred, target) + beta * F.binary_cross_entropy(pred, target)


@dataclass(frozen=True)
class ProjectionWeights:
    inside: float = 1.0
    outside: float = 1.5
    order: float = 1.0


def projection_terms(pred: torch.Tensor, gt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(t_l, t_r): where the predicted points project on the ground-truth segment g_l → g_r.

    t = (p − g_l)·v with v = (g_r − g_l)/‖g_r − g_l‖², so t = 0 at g_l and t = 1 at g_r: the
    paper's "0 ≤ t ≤ 1 means inside the segment" needs the squared length here.
    """
    pl, pr, gl, gr = pred[:, 0:2], pred[:, 2:4], gt[:, 0:2], gt[:, 2:4]
    seg = gr - gl
    v = seg / (seg * seg).sum(1, keepdim=True).clamp_min(1e-12)
    return ((pl - gl) * v).sum(1), ((pr - gl) * v).sum(1)


def _outside(t: torch.Tensor, inside: torch.Tensor, w: ProjectionWeights) -> torch.Tensor:
    return torch.where(t < 0, w.outside * (-t), torch.where(t > 1, w.outside * (t - 1), inside))


def projection_loss(pred: torch.Tensor, gt: torch.Tensor,
                    w: ProjectionWeights = ProjectionWeights()) -> torch.Tensor:
    """L_proj = L_order + L_dist, averaged over the batch (paper §3.2.3).

    L_order = λ_order (|t_l − 0| + |t_r − 1|)
    L_dist  = ½ (pd_l + pd_r), pd_l = λ_inside |t_l| inside [0, 1], else λ_outside × the
    distance past the segment's end; pd_r the same about t_r = 1.
    """
    tl, tr = projection_terms(pred, gt)
    order = w.order * (tl.abs() + (tr - 1).abs())
    pd_l = _outside(tl, w.inside * tl.abs(), w)
    pd_r = _outside(tr, w.inside * (tr - 1).abs(), w)
    return (order + 0.5 * (pd_l + pd_r)).mean()


def action_loss(pred: torch.Tensor, gt: torch.Tensor, *, use_projection: bool,
                mse_weight: float = 0.9, proj_weight: float = 0.1,
                w: ProjectionWeights = ProjectionWeights()) -> torch.Tensor:
    """MSE alone, or 0.9·MSE + 0.1·L_proj (from epoch 31 in the paper's schedule)."""
    mse = F.mse_loss(pred, gt)
    if not use_projection:
        return mse
    return mse_weight * mse + proj_weight * projection_loss(pred, gt, w)
