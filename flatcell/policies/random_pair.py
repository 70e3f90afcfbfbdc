"""A uniformly random left candidate and right candidate: the floor every policy must beat."""

from __future__ import annotations

import numpy as np

from flatcell.cell import Action
from flatcell.perception import Perception
from flatcell.policies import Policy


class RandomPair(Policy):
    name = "random"
    version = "1"

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        c = seen.candidates
        left = c.left[rng.integers(len(c.left))]
        right = c.right[rng.integers(len(c.right))]
        return Action(left=(float(left[0]), float(left[1])),
                      right=(float(right[0]), float(right[1])))
