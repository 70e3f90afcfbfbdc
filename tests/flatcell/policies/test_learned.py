"""The shipped imitation policy: it loads, acts on a simulated camera image with candidates of
the right sides, and does not repeat a pull that changed nothing."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from flatcell.perception import Perception, perceive
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED
from tests.helpers import shared_sim_library

IL = SHIPPED[0]


@pytest.fixture(scope="module")
def seen() -> Iterator[Perception]:
    from sim.cell import SimCell

    cell = SimCell("I", library=shared_sim_library())
    try:
        yield perceive(cell.reset(5001).image, full_area_px=cell.full_area_px)
    finally:
        cell.close()


def is_candidate(points: np.ndarray, point: tuple[float, float]) -> bool:
    return bool((np.abs(points - np.array(point)).sum(axis=1) == 0).any())


def test_the_shipped_checkpoint_is_small_and_loads() -> None:
    assert IL.path.exists() and IL.path.stat().st_size <= 20 * 2**20
    assert IL.path.with_suffix(".md").exists()  # the model card
    policy = LearnedPolicy(IL.path)
    assert policy.cfg.crop_side is not None  # the CPU recipe: a crop around the fabric


@pytest.mark.parametrize("tta", [False, True])
@pytest.mark.parametrize("decision", ["an", "pn"])
def test_it_acts_on_a_simulated_image_with_candidates_of_each_side(
        seen: Perception, decision: str, tta: bool) -> None:
    policy = LearnedPolicy(IL.path, decision=decision, tta=tta)  # type: ignore[arg-type]
    action = policy.act(seen, np.random.default_rng(0))
    assert is_candidate(seen.candidates.left, action.left)
    assert is_candidate(seen.candidates.right, action.right)
    assert policy.last_map is not None and policy.last_map.shape == seen.segmentation.mask.shape
    again = LearnedPolicy(IL.path, decision=decision, tta=tta).act(  # type: ignore[arg-type]
        seen, np.random.default_rng(1))
    assert again == action  # deterministic: the same image, the same pair


def test_unsnapped_points_come_back_in_source_pixels_on_the_fabric(seen: Perception) -> None:
    action = LearnedPolicy(IL.path, decision="an", snap=False).act(seen, np.random.default_rng(0))
    for x, y in (action.left, action.right):
        assert 0 <= x < 256 and 0 <= y < 256
        assert seen.segmentation.mask[round(y), round(x)] == 1


def test_a_pull_that_changed_nothing_is_not_repeated(seen: Perception) -> None:
    policy = LearnedPolicy(IL.path)
    first = policy.act(seen, np.random.default_rng(0)).as_array()
    # The same image again: the operation left the coverage as it was.
    second = policy.act(replace(seen), np.random.default_rng(0)).as_array()
    moved = np.linalg.norm((second - first).reshape(2, 2), axis=1)
    assert moved.max() > policy.repeat_px
    third = policy.act(seen, np.random.default_rng(0)).as_array()
    assert not any(np.linalg.norm((third - f).reshape(2, 2), axis=1).max() <= policy.repeat_px
                   for f in (first, second))
    # Without the option it is the paper's policy: the same pair every time.
    plain = LearnedPolicy(IL.path, avoid_repeats=False)
    assert (plain.act(seen, np.random.default_rng(0)).as_array() == first).all()
    assert (plain.act(seen, np.random.default_rng(0)).as_array() == first).all()
