"""Beyond the paper's starts: the critic's guard (a pair expected to lose coverage is not
executed; when none is expected to keep the cloth the trial is stopped), the episode's
do-no-harm rule, and the decision over two points anywhere on the fabric."""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from flatcell.episode import DoNoHarm, Episode
from flatcell.perception import Perception, perceive
from flatcell.policies import learned
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.shipped import SHIPPED
from sim.cell import SimCell
from tests.helpers import shared_sim_library

RL2 = next(s for s in SHIPPED if (s.name, s.version) == ("rl", 2))


@pytest.fixture(scope="module")
def cell() -> Iterator[SimCell]:
    c = SimCell("I", library=shared_sim_library())
    yield c
    c.close()


@pytest.fixture(scope="module")
def seen(cell: SimCell) -> Perception:
    return perceive(cell.reset(5003).image, full_area_px=cell.full_area_px)


def test_the_rule_stops_a_trial_that_keeps_losing_and_only_that() -> None:
    rule = DoNoHarm()
    assert rule.verdict(0.70, []) is None
    assert rule.verdict(0.70, [0.75, 0.74]) is None  # one small loss
    assert rule.verdict(0.70, [0.80, 0.66]) is None  # one loss, still near the start
    why = rule.verdict(0.70, [0.75, 0.72, 0.69])
    assert why is not None and "2 operations in a row" in why and "0.75 → 0.72 → 0.69" in why
    why = rule.verdict(0.63, [0.50])
    assert why is not None and "under the start's 0.63" in why


def test_with_a_limit_no_pair_meets_the_guard_stops_the_trial_before_any_operation(
        cell: SimCell, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(learned, "GUARD_Q", 10.0)  # every pair "expected to lose"
    policy = LearnedPolicy(RL2.path, guard=True)
    obs = cell.reset(5003)
    episode = Episode(cell, policy, seed=5003, max_ops=3)
    assert list(episode.run(obs)) == []
    assert episode.status == "stopped"
    assert episode.refusal is not None and "expects each of" in episode.refusal
    assert "pairs to lose coverage" in episode.refusal


def test_the_guard_leaves_a_pair_the_critic_expects_to_gain_alone(seen: Perception) -> None:
    rng = np.random.default_rng(0)
    plain = LearnedPolicy(RL2.path).act(seen, rng)
    guarded = LearnedPolicy(RL2.path, guard=True)
    assert guarded.act(seen, rng) == plain  # the critic's own pick is expected to gain
    pred = guarded.predict(seen)
    assert guarded.q_values(pred, [plain.as_array()])[0] >= learned.GUARD_Q


def test_a_guard_needs_a_critic() -> None:
    il = next(s for s in SHIPPED if s.name == "il")
    with pytest.raises(ValueError, match="guard=true needs one"):
        LearnedPolicy(il.path, guard=True)


def test_any_two_points_lie_on_the_fabric_apart_and_uncrossed(seen: Perception) -> None:
    policy = LearnedPolicy(RL2.path, pairs="any")
    anywhere = policy._anywhere(seen)
    band = np.abs(anywhere[:, 0] - seen.candidates.center_x) <= 6
    assert band.any()  # the centre band's points are candidates too
    assert len(anywhere) > len(seen.candidates.all)
    pred = policy.predict(seen)
    pairs = policy._top_pairs(seen, pred, 20)
    spacing = seen.candidates.spacing_px
    for a in [policy.act(seen, np.random.default_rng(0)).as_array(), *pairs]:
        left, right = a[:2], a[2:]
        assert left[0] <= right[0]  # the arms do not cross
        assert np.linalg.norm(left - right) >= 3 * spacing
        for p in (left, right):
            assert (np.abs(anywhere - p).sum(axis=1) == 0).any()
    # Pairs on one side of the centre line are allowed (the paper's split is not imposed).
    sides = [(a[0] < seen.candidates.center_x) == (a[2] < seen.candidates.center_x)
             for a in policy._top_any(seen, pred, 400)]
    assert any(sides)
