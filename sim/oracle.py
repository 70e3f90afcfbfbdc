"""The simulation oracle: a demonstrator that uses what only the simulator knows.

Each candidate pair is scored by its *slack*: the two nearest cloth vertices' distance in the
cloth's rest shape minus their distance now. Pulling two points apart can only flatten what lies
between them, and slack is how much cloth is bunched up there. The top K pairs are tried by
simulated rollouts from the saved state (save/restore, no re-crumpling); the best outcome wins,
and the first pair to reach success ends the search.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flatcell.cell import SUCCESS_COVERAGE, Action, Observation
from flatcell.config import default
from flatcell.perception import Perception, PerceptionSettings, perceive, segment_image
from flatcell.policies import ORACLE, ORACLE_VERSION, Policy
from flatcell.vision.candidates import CandidateSet
from sim.cell import SimCell


@dataclass
class OracleChoice:
    action: Action
    coverage_after: float
    tries: int
    slack_m: float
    seconds: float
    ranked: list[tuple[float, Action]] = field(default_factory=list)


class Oracle:
    name = ORACLE
    version = ORACLE_VERSION

    def __init__(self, cell: SimCell, *, top_k: int = 4,
                 spacing_px: int = default("candidate_spacing_px"),
                 band_px: int = default("center_band_px")) -> None:
        self.cell = cell
        self.top_k = top_k
        self.spacing_px = spacing_px
        self.band_px = band_px

    def coverage(self, obs: Observation) -> float:
        return segment_image(obs.image, background=obs.background).coverage(obs.full_area_px)

    def _vertices_for(self, pixels: np.ndarray) -> np.ndarray:
        """The cloth vertex a pad pressing at each pixel would take: the top one nearby."""
        cloth = self.cell.cloth()
        pts = self.cell.calibration.pixel_to_table(pixels.astype(float))
        d = np.linalg.norm(cloth[None, :, :2] - pts[:, None, :2], axis=2)
        # Among vertices within 1.5 cm, the highest (the layer the pad touches first).
        near = d < 0.015
        score = np.where(near, -cloth[None, :, 2], np.inf) + np.where(near, 0.0, d)
        return np.argmin(score, axis=1)

    def rank(self, cands: CandidateSet) -> list[tuple[float, Action]]:
        cell = self.cell
        vl, vr = self._vertices_for(cands.left), self._vertices_for(cands.right)
        rest = cell.rest_xy
        now = cell.cloth()[:, :2]
        rest_d = np.linalg.norm(rest[vl][:, None] - rest[vr][None], axis=2)
        now_d = np.linalg.norm(now[vl][:, None] - now[vr][None], axis=2)
        slack = rest_d - now_d
        order = np.argsort(slack, axis=None)[::-1]
        out: list[tuple[float, Action]] = []
        used_l: dict[int, int] = {}
        used_r: dict[int, int] = {}
        for flat in order:
            i, j = (int(v) for v in np.unravel_index(flat, slack.shape))
            # Spread the tries: each point in at most two of them, so that one bad point
            # (unreachable, or on a fold that a pull cannot open) does not sink them all.
            if used_l.get(i, 0) >= 2 or used_r.get(j, 0) >= 2:
                continue
            used_l[i] = used_l.get(i, 0) + 1
            used_r[j] = used_r.get(j, 0) + 1
            out.append((float(slack[i, j]), Action.from_array(
                np.concatenate([cands.left[i], cands.right[j]]))))
            if len(out) == self.top_k:
                break
        return out

    def choose(self, obs: Observation) -> OracleChoice:
        cands = perceive(obs.image, settings=PerceptionSettings(spacing_px=self.spacing_px,
                                                               band_px=self.band_px),
                         full_area_px=self.cell.full_area_px, background=obs.background).candidates
        return self.choose_from(cands)

    def choose_from(self, cands: CandidateSet) -> OracleChoice:
        """The best of the top-ranked pairs, by rollouts from the cell's current state."""
        t0 = time.perf_counter()
        ranked = self.rank(cands)
        state = self.cell.snapshot()
        best: tuple[float, int] = (-np.inf, 0)
        tries = 0
        for k, (_, action) in enumerate(ranked):
            tries += 1
            outcome = self.cell.execute(action)
            cov = self.coverage(self.cell.observe()) if outcome.ok else -np.inf
            self.cell.restore(state)
            if cov > best[0]:
                best = (cov, k)
            if cov >= SUCCESS_COVERAGE:
                break
        slack, action = ranked[best[1]]
        return OracleChoice(action=action, coverage_after=best[0], tries=tries, slack_m=slack,
                            seconds=time.perf_counter() - t0, ranked=ranked)


class OraclePolicy(Policy):
    """The oracle as a Policy: it needs the simulated cell it acts in (SimCell.oracle)."""

    name = "oracle"
    version = Oracle.version

    def __init__(self, cell: SimCell, **kwargs: int) -> None:
        self.oracle = Oracle(cell, **kwargs)

    def act(self, seen: Perception, rng: np.random.Generator) -> Action:
        return self.oracle.choose_from(seen.candidates).action
