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


def test_with_tta_the_critic_scores_a_mirrored_picture_as_the_picture() -> None:
    """tta averages the critic's Q over the picture's four flips too: the mirror image's Q of
    each mirrored pair is the picture's (up to the crop's pixel rounding), and it picks the
    mirrored pair; without it the critic's scores of the two differ twice as much."""
    from sim.cell import SimCell

    rl5 = next(s for s in SHIPPED if (s.name, s.version) == ("rl", 5))
    cell = SimCell("I", library=shared_sim_library())
    try:
        obs = cell.reset(5001)
        full = cell.full_area_px
    finally:
        cell.close()
    seen = perceive(obs.image, full_area_px=full)
    mirror = perceive(np.ascontiguousarray(obs.image[:, ::-1]), full_area_px=full)
    w = obs.image.shape[1]
    gaps = {}
    for tta in (False, True):
        policy = LearnedPolicy(rl5.path, tta=tta)
        pairs = policy.candidate_pairs(seen, 8)
        mirrored = [np.array([w - 1 - p[2], p[3], w - 1 - p[0], p[1]], float) for p in pairs]
        q = policy.q_values(policy.predict(seen), pairs)
        qm = policy.q_values(policy.predict(mirror), mirrored)
        gaps[tta] = float(np.abs(q - qm).max())
        if tta:
            assert int(np.argmax(q)) == int(np.argmax(qm))
    assert gaps[True] < 0.05 and gaps[True] < 0.6 * gaps[False], gaps


def test_with_wrinkle_the_critic_also_scores_the_wrinkle_baselines_pair(seen: Perception) -> None:
    """wrinkle=true: the wrinkle baseline's pair is one more pair the critic chooses among
    (and collect branches try); the best-scored pair is executed."""
    from flatcell.cell import Action
    from flatcell.jobs.params import parse_learned
    from flatcell.policies.wrinkle import WrinkleBaseline

    rl4 = next(s for s in SHIPPED if (s.name, s.version) == ("rl", 4))
    detector = WrinkleBaseline().act(seen, np.random.default_rng(0))
    wrinkle = np.array([*detector.left, *detector.right], dtype=float)
    policy = LearnedPolicy(rl4.path, wrinkle=True)
    chosen, q, pairs = policy.critic_choice(seen, policy.predict(seen))
    at = [k for k, p in enumerate(pairs) if np.array_equal(p, wrinkle)]
    assert at, "the wrinkle baseline's pair is not among the critic's"
    assert np.array_equal(chosen, pairs[int(np.argmax(q))]) and q[at[0]] <= q.max()
    plain = LearnedPolicy(rl4.path)
    assert len(plain.critic_choice(seen, plain.predict(seen))[2]) == len(pairs) - 1
    assert any(np.array_equal(p, wrinkle) for p in policy.candidate_pairs(seen, 3))
    assert policy.act(seen, np.random.default_rng(0)) == Action.from_array(chosen)
    with pytest.raises(ValueError, match="has no critic"):
        LearnedPolicy(IL.path, wrinkle=True)
    with pytest.raises(ValueError, match="needs decision=critic"):
        LearnedPolicy(rl4.path, wrinkle=True, decision="an")
    assert parse_learned("learned/rl@4?wrinkle=true")[1] == {"wrinkle": True}
    with pytest.raises(ValueError, match="wrinkle='yes'"):
        parse_learned("learned/rl@4?wrinkle=yes")
