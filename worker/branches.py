"""Branches: other pairs tried from a step's state before the trial's own operation (sim only).

A `collect` job with ``branches`` K > 0 snapshots the cell at each decision, executes K other
pairs — a learned policy's next candidate pairs (``branch_top`` of them: its AN's and PN map's
pairs and the map's best, the pairs its critic decision chooses among), then the step's own
pair plus N(0, σ_b²) px on each coordinate, each point snapped to the
nearest candidate of its arm, all K distinct and unlike the step's own — observing each outcome
and restoring the snapshot after each, then lets the trial go on with its own pair. Snapped,
the branches are the neighbouring candidate pairs the policy's decisions choose among (σ_b = 12
px is one candidate spacing), not presses between grid points or off the cloth. Each state is
then seen with K + 1 actions and their rewards: what a critic needs to rank the actions of one
state (one action per state teaches it mostly which states are easy), and what lets the actor
imitate the best pair that was tried. Only a cell that can restore its state can do this; a
real cell cannot undo a pull.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import numpy as np

from flatcell.calibration import OffTable
from flatcell.cell import Action, Cell, Observation, Snapshots, reward
from flatcell.db.models import StepBranch
from flatcell.errors import InvalidInput
from flatcell.images import encode_png
from flatcell.perception import Perception
from flatcell.storage import Store
from flatcell.vision.candidates import nearest

BRANCH_STREAM = 1000  # keys the branches' draws apart from the step's own (Episode's rng)


def try_branches(cell: Cell, store: Store, see, *, trial_id: int, seed: int, trial_index: int,
                 step: int, obs: Observation, seen: Perception, action: Action, count: int,
                 sigma_px: float, proposals: Sequence[np.ndarray] = ()) -> list[StepBranch]:
    """Execute ``count`` other pairs from the cell's current state, each undone: first those of
    ``proposals`` (a learned policy's other candidate pairs) unlike ``action``, then noisy
    variants of ``action``. The rows to write with the step; the cell is back in its state when
    this returns."""
    if not isinstance(cell, Snapshots):
        raise InvalidInput(f"branches need a cell that restores its state; the {cell.kind} "
                           "cell cannot undo a pull")
    state = cell.snapshot()
    lim = float(obs.image.shape[0] - 1)
    rows: list[StepBranch] = []
    rng = np.random.default_rng([seed, trial_index, step, BRANCH_STREAM])
    own = action.as_array()
    taken = {_key(own)}
    pairs: list[np.ndarray] = []
    for p in proposals:
        if len(pairs) < count and _key(p) not in taken:
            taken.add(_key(p))
            pairs.append(np.asarray(p, dtype=float))
    pairs += _distinct_pairs(rng, own, seen, count - len(pairs), sigma_px, lim, taken)
    for b, pair in enumerate(pairs, start=1):
        try:
            noise = pair - own
            alt = Action.from_array(pair)
            with contextlib.suppress(OffTable):
                alt = alt.located(obs.calibration)
            outcome = cell.execute(alt)
            row = StepBranch(trial_id=trial_id, step_index=step, branch=b,
                             status="ok" if outcome.ok else "failed",
                             action_px=alt.as_array().round(3).tolist(),
                             noise_px=noise.round(3).tolist(), stop_reason=outcome.stop_reason,
                             error=outcome.error)
            if outcome.ok:
                after = cell.observe()
                after_seen = see(after)
                row.after_sha = store.put_step_png(encode_png(after.image))
                row.coverage_after = after_seen.coverage
                row.reward = reward(seen.coverage, after_seen.coverage)
            rows.append(row)
        finally:
            cell.restore(state)
    return rows


def _key(pair: np.ndarray) -> tuple[int, ...]:
    return tuple(np.round(pair).astype(int))


def _distinct_pairs(rng: np.random.Generator, own: np.ndarray, seen: Perception, count: int,
                    sigma_px: float, lim: float, seen_pairs: set[tuple[int, ...]],
                    tries: int = 20) -> list[np.ndarray]:
    """Up to ``count`` candidate pairs near ``own``, none in ``seen_pairs`` nor equal to each
    other (fewer when the neighbourhood holds fewer)."""
    left, right = seen.candidates.left, seen.candidates.right
    out: list[np.ndarray] = []
    for _ in range(count * tries):
        if len(out) == count or not len(left) or not len(right):
            break
        p = np.clip(own + rng.normal(0.0, sigma_px, size=4), 0.0, lim)
        pair = np.concatenate([nearest(left, p[:2]), nearest(right, p[2:])]).astype(float)
        if _key(pair) not in seen_pairs:
            seen_pairs.add(_key(pair))
            out.append(pair)
    return out
