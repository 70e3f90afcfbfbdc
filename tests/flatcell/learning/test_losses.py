"""The projection loss against values worked by hand, and the PN loss's pieces."""

from __future__ import annotations

import pytest
import torch

from flatcell.learning.losses import (
    ProjectionWeights,
    action_loss,
    dice_loss,
    projection_loss,
    projection_terms,
    proposal_loss,
)

# Ground truth: g_l = (0, 0), g_r = (1, 0) in normalised coordinates (t is then simply x).
GT = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
W = ProjectionWeights(inside=1.0, outside=1.5, order=1.0)


def loss(pl: tuple[float, float], pr: tuple[float, float]) -> float:
    return float(projection_loss(torch.tensor([[*pl, *pr]]), GT, W))


def test_points_on_the_ground_truth_cost_nothing() -> None:
    assert loss((0.0, 0.0), (1.0, 0.0)) == pytest.approx(0.0)


def test_inside_the_segment() -> None:
    # t_l = 0.2, t_r = 0.7: order = 0.2 + 0.3 = 0.5; dist = ½(1.0·0.2 + 1.0·0.3) = 0.25
    assert loss((0.2, 0.1), (0.7, -0.3)) == pytest.approx(0.75)


def test_before_the_segment() -> None:
    # t_l = −0.4 (outside, before g_l), t_r = 1.0: order = 0.4; dist = ½(1.5·0.4 + 0) = 0.3
    assert loss((-0.4, 0.0), (1.0, 0.0)) == pytest.approx(0.7)


def test_beyond_the_segment() -> None:
    # t_l = 0, t_r = 1.5 (past g_r): order = 0.5; dist = ½(0 + 1.5·0.5) = 0.375
    assert loss((0.0, 0.2), (1.5, 0.0)) == pytest.approx(0.875)


def test_swapped_points_cost_most() -> None:
    # t_l = 1, t_r = 0: order = 1 + 1 = 2; both inside: dist = ½(1·1 + 1·1) = 1
    assert loss((1.0, 0.0), (0.0, 0.0)) == pytest.approx(3.0)
    assert loss((1.0, 0.0), (0.0, 0.0)) > loss((0.0, 0.0), (1.0, 0.0))


def test_t_is_normalised_by_the_squared_length() -> None:
    gt = torch.tensor([[0.2, 0.2, 0.6, 0.5]])  # length 0.5
    pred = torch.tensor([[0.4, 0.35, 0.6, 0.5]])  # left point halfway, right point on g_r
    tl, tr = projection_terms(pred, gt)
    assert float(tl) == pytest.approx(0.5) and float(tr) == pytest.approx(1.0)


def test_action_loss_mixes_mse_and_projection() -> None:
    pred = torch.tensor([[0.2, 0.1, 0.7, -0.3]])
    mse = float(((pred - GT) ** 2).mean())
    assert float(action_loss(pred, GT, use_projection=False)) == pytest.approx(mse)
    mixed = float(action_loss(pred, GT, use_projection=True, w=W))
    assert mixed == pytest.approx(0.9 * mse + 0.1 * 0.75)


def test_proposal_loss_parts() -> None:
    target = torch.zeros(1, 1, 8, 8)
    target[..., 2, 3] = 1
    assert float(dice_loss(target, target)) == pytest.approx(0.0)
    bad = torch.full_like(target, 0.5)
    assert float(proposal_loss(bad, target)) > float(proposal_loss(target * 0.98 + 0.01, target))
