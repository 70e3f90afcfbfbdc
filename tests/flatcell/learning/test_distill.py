"""The distillation's print augmentation (flatcell/learning/distill.py `overprint`)."""

from __future__ import annotations

import numpy as np
import torch

from flatcell.learning.distill import DistillArrays, _overprinted, clean_rows, overprint


def _cloth(n: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A canonical input: a cloth in the middle, lit a little unevenly, with one dark crease
    across it; and the same cloth without the crease."""
    mask = np.zeros((n, n), np.float32)
    mask[12:52, 10:54] = 1
    light = 0.72 + 0.16 * np.mgrid[0:n, 0:n][1] / n
    grey = (mask * light).astype(np.float32)
    creased = grey.copy()
    creased[30:33, 10:54] *= 0.6
    return creased, grey, mask


def test_a_print_lands_on_the_cloth_only_and_keeps_its_crease() -> None:
    grey, uncreased_grey, mask = _cloth()
    for seed in range(20):
        out = overprint(grey, mask, np.random.default_rng(seed))
        uncreased = overprint(uncreased_grey, mask, np.random.default_rng(seed))  # the same print
        assert out.shape == grey.shape and out.dtype == np.float32
        assert np.all(out[mask == 0] == 0) and out.min() >= 0 and out.max() <= 1
        # Two printed colours: along a line of equal light, two levels (a blur-free render).
        assert len(np.unique(uncreased[12:52, 40].round(4))) == 2
        # ... and under the same print the crease is still darker than the cloth without it.
        assert out[30:33, 10:54].mean() < uncreased[30:33, 10:54].mean() - 0.01


def test_no_share_leaves_the_batch_and_the_random_draws_as_they_were() -> None:
    grey, _, mask = _cloth()
    batch = {"seg": torch.from_numpy(grey)[None, None].repeat(4, 1, 1, 1),
             "mask": torch.from_numpy(mask)[None, None].repeat(4, 1, 1, 1)}
    rng = np.random.default_rng(0)
    assert _overprinted(batch, 0.0, rng) is batch
    assert rng.random() == np.random.default_rng(0).random()  # nothing drawn
    printed = _overprinted(batch, 1.0, np.random.default_rng(1))
    assert all(not torch.equal(printed["seg"][i], batch["seg"][i]) for i in range(4))
    assert torch.equal(batch["seg"][0, 0], torch.from_numpy(grey))  # the data is not changed


def test_each_states_first_row_is_its_clean_picture() -> None:
    state = np.array([0, 0, 0, 1, 1, 2, 3, 3])
    n, s = len(state), 4
    data = DistillArrays(seg=np.zeros((n, 1, s, s)), mask=np.zeros((n, 1, s, s)),
                         candidates=np.zeros((n, 1, s, s)), pn=np.zeros((n, 1, s, s)),
                         an=np.zeros((n, 4)), pairs=np.zeros((n, 10, 4)), q=np.zeros((n, 10)),
                         has_pair=np.zeros((n, 10), bool), state=state)
    assert clean_rows(data).tolist() == [True, False, False, True, False, True, True, False]
