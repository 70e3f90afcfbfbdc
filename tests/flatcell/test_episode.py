"""The episode on a picture with no fabric in it: the trial is refused in words, the policy is
never asked, and nothing raises (a NoFabricError used to end the whole job)."""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from flatcell.episode import Episode, Seeing
from flatcell.policies.random_pair import RandomPair
from sim.cell import SimCell


class Asked(RandomPair):
    def __init__(self) -> None:
        self.times = 0

    def act(self, seen, rng):  # type: ignore[no-untyped-def]
        self.times += 1
        return super().act(seen, rng)


def test_a_picture_without_the_cloth_is_refused_not_raised() -> None:
    cell = SimCell("I")
    try:
        flat = cell.reset_to(cell.cloth() + np.array([0.8, 0.0, 0.0]), settle_s=0.05)
        seen = Seeing()(flat)
        assert seen.refusal is not None and seen.refusal.startswith("no fabric found")
        assert seen.coverage == 0.0 and len(seen.candidates.all) == 0 and seen.outline == []
        policy = Asked()
        episode = Episode(cell, policy, seed=0, max_ops=3)
        assert list(episode.run(flat)) == []
        assert episode.status == "refused" and episode.refusal == seen.refusal
        assert policy.times == 0
    finally:
        cell.close()
