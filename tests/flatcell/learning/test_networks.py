"""Shapes, the flips, an overfit of a tiny set, and determinism with a seed on CPU."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flatcell.learning.data import Arrays, flip_batch, split
from flatcell.learning.networks import ActionNet, ProposalNet, haar_downsample
from flatcell.learning.train import TrainConfig, outside_fraction, train_an, train_both, train_pn
from flatcell.vision.maps import grasp_map


def tiny(n: int = 6, size: int = 32, seed: int = 0) -> Arrays:
    rng = np.random.default_rng(seed)
    seg, cand, grasp, mask, pts = [], [], [], [], []
    for _ in range(n):
        m = np.zeros((size, size), np.float32)
        x0, y0 = rng.integers(2, 8, size=2)
        m[y0:size - y0, x0:size - x0] = 1
        c = np.zeros_like(m)
        c[y0 + 2:size - y0 - 2:4, x0 + 2:size - x0 - 2:4] = 1
        ys, xs = np.nonzero(c)
        left = (float(xs.min()), float(ys[np.argmin(xs)]))
        right = (float(xs.max()), float(ys[np.argmax(xs)]))
        seg.append(m * rng.uniform(0.6, 1.0, m.shape).astype(np.float32))
        cand.append(c)
        mask.append(m)
        grasp.append(grasp_map((size, size), [left, right], radius_px=1).astype(np.float32))
        pts.append([left[0] / size, left[1] / size, right[0] / size, right[1] / size])
    st = lambda xs: np.stack(xs)[:, None]  # noqa: E731
    return Arrays(st(seg), st(cand), st(grasp), st(mask), np.array(pts, np.float32),
                  np.arange(n))


SMALL = TrainConfig(image_size=32, pn_width=4, an_widths=(4, 8, 8, 16), pn_epochs=3,
                    an_epochs=3, proj_from_epoch=2, pn_batch=4, an_batch=4, threads=1)


@torch.no_grad()
def test_shapes_and_ranges() -> None:
    pn = ProposalNet(width=4)
    x = torch.rand(2, 1, 64, 64)
    c = (torch.rand(2, 1, 64, 64) > 0.95).float()
    g = pn(x, c)
    assert g.shape == (2, 1, 64, 64) and float(g.min()) > 0 and float(g.max()) < 1
    for fusion in ("attention", "gating"):
        an = ActionNet(widths=(4, 8, 8, 16), image_size=64, fusion=fusion)  # type: ignore[arg-type]
        a = an(x, g, (x > 0.5).float())
        assert a.shape == (2, 4) and float(a.min()) >= 0 and float(a.max()) <= 1
    assert haar_downsample(torch.ones(1, 3, 8, 8)).shape == (1, 12, 4, 4)
    # The LL band of a constant image carries it all; the detail bands are zero.
    bands = haar_downsample(torch.ones(1, 1, 4, 4))
    assert torch.allclose(bands[0, 0], torch.full((2, 2), 2.0))
    assert float(bands[0, 1:].abs().sum()) == 0


@torch.no_grad()
def test_the_candidate_map_reaches_the_decoder() -> None:
    torch.manual_seed(0)
    pn = ProposalNet(width=4).eval()
    x = torch.rand(1, 1, 32, 32)
    a = torch.zeros(1, 1, 32, 32)
    b = a.clone()
    b[..., 10, 10] = 1
    assert not torch.allclose(pn(x, a), pn(x, b))


def test_a_horizontal_flip_swaps_left_and_right() -> None:
    data = tiny(2).tensors()
    out = flip_batch(data, torch.tensor([True, False]), torch.tensor([False, False]))
    p, q = data["points"][0], out["points"][0]
    assert torch.allclose(q, torch.stack([1 - p[2], p[3], 1 - p[0], p[1]]))
    assert q[0] <= q[2]  # the new left point is still left of the right one
    assert torch.equal(out["points"][1], data["points"][1])
    assert torch.equal(out["mask"][0], data["mask"][0].flip(-1))
    v = flip_batch(data, torch.tensor([False, False]), torch.tensor([True, True]))
    assert torch.allclose(v["points"][:, [1, 3]], 1 - data["points"][:, [1, 3]])


def test_each_flip_undoes_itself() -> None:
    """What test-time flips rely on: flipping an answer back gives the answer to the original."""
    data = tiny(4).tensors()
    h, v = torch.tensor([True, False, True, False]), torch.tensor([False, True, True, False])
    twice = flip_batch(flip_batch(data, h, v), h, v)
    for key, value in data.items():
        assert torch.allclose(twice[key], value), key


def test_overfit_a_tiny_set() -> None:
    data = tiny(4)
    cfg = TrainConfig(**{**SMALL.__dict__, "pn_epochs": 120, "an_epochs": 150, "pn_lr": 1e-2,
                         "an_lr": 2e-3, "proj_from_epoch": 1000, "augment": False})
    torch.set_num_threads(1)
    pn, pn_curve = train_pn(data, data, cfg)
    assert pn_curve["train_loss"][-1] < 0.3 * pn_curve["train_loss"][0]
    an, an_curve = train_an(data, data, pn, cfg)
    an.eval()
    assert an_curve["val_mse"][-1] < 2e-3  # the four labels learnt
    assert an_curve["val_mse"][-1] < 0.05 * an_curve["val_mse"][0]


def test_training_is_deterministic_with_a_seed() -> None:
    data = tiny(6)
    train, val = split(data, 0.34, seed=1)
    a = train_both(train, val, SMALL)
    b = train_both(train, val, SMALL)
    assert a.curves == b.curves
    for (_, pa), (_, pb) in zip(a.an.state_dict().items(), b.an.state_dict().items(), strict=True):
        assert torch.equal(pa, pb)
    assert set(np.unique(val.image_ids)).isdisjoint(train.image_ids)


def test_outside_fraction_counts_images_with_a_point_off_the_mask() -> None:
    mask = torch.zeros(2, 1, 10, 10)
    mask[:, :, 2:8, 2:8] = 1
    inside = torch.tensor([[0.4, 0.4, 0.6, 0.6], [0.3, 0.5, 0.7, 0.5]])
    assert outside_fraction(inside, mask) == 0.0
    one_out = torch.tensor([[0.4, 0.4, 0.95, 0.6], [0.3, 0.5, 0.7, 0.5]])
    assert outside_fraction(one_out, mask) == pytest.approx(0.5)
