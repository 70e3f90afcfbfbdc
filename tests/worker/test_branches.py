"""Collect branches on the real simulated cell: other pairs tried from each step's state, each
undone, stored beside the step, and seen by the RL dataset as tuples of that state."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from flatcell.config import Settings
from flatcell.db.models import Step, StepBranch, Trial
from flatcell.db.session import Database
from flatcell.images import read_png
from flatcell.learning.rl_data import anchored_share, build_tuples, with_anchors
from flatcell.perception import PerceptionSettings, perceive
from flatcell.storage import Store
from tests.worker.test_learning_jobs import run_job

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]
IL = "learned/il@1"


@pytest.mark.shipped
def test_branches_are_stored_undone_and_become_tuples_of_their_state(
        settings: Settings, db: Database) -> None:
    # One trial of two steps: the second step shows the trial went on from its own state.
    common = {"policy": IL, "trials": 1, "max_ops": 2, "seed_start": 740,
              "explore_fraction": 0.0}
    plain = run_job(settings, db, "collect", common)
    branched = run_job(settings, db, "collect", {**common, "branches": 2})
    store = Store(settings.data_dir)
    with db.session() as s:
        def steps(job: int) -> list[Step]:
            return list(s.scalars(select(Step).join(Trial).where(Trial.job_id == job)
                                  .order_by(Trial.index, Step.index)))
        without, with_ = steps(plain), steps(branched)
        assert len(with_) == 2
        # The trial went on with its own pair from its own state: branching changed nothing.
        assert [(st.action_px, st.coverage_after) for st in without] == \
            [(st.action_px, st.coverage_after) for st in with_]
        rows = list(s.scalars(select(StepBranch).join(Trial).where(Trial.job_id == branched)))
        by_step: dict[tuple[int, int], list[StepBranch]] = {}
        for b in rows:
            by_step.setdefault((b.trial_id, b.step_index), []).append(b)
        assert set(by_step) == {(st.trial_id, st.index) for st in with_}
        for st in with_:
            seen = perceive(read_png(store.step_path(st.before_sha)), full_area_px=1.0,
                            settings=PerceptionSettings.of(settings))
            left = {tuple(p) for p in seen.candidates.left.tolist()}
            right = {tuple(p) for p in seen.candidates.right.tolist()}
            mine = by_step[(st.trial_id, st.index)]
            pairs = {tuple(b.action_px) for b in mine}
            # Two distinct candidate pairs, none the step's own, each with its outcome.
            assert len(mine) == 2 and len(pairs) == 2 and tuple(st.action_px) not in pairs
            for b in mine:
                assert tuple(b.action_px[:2]) in left and tuple(b.action_px[2:]) in right
                assert np.allclose(np.subtract(b.action_px, st.action_px), b.noise_px)
                assert b.status != "ok" or (b.reward is not None and b.after_sha)

        data, stats = build_tuples(s, store, settings, [branched], image_size=64,
                                   crop_side=160)
    ok = sum(b.status == "ok" for b in rows)
    assert stats.tuples == len(with_) + ok and stats.branched == ok == int(data.explored.sum())
    for st in with_:  # a step and its branches: one state, one image, one chosen pair
        same = data.state_ids == st.id
        assert same.sum() == 1 + sum(b.status == "ok" for b in by_step[(st.trial_id,
                                                                        st.index)])
        assert np.all(data.seg[same] == data.seg[same][0])
        assert np.allclose(data.policy_action[same], data.policy_action[same][0])

    # The actor's anchor: where the step's own pair did not flatten the cloth, the best tried
    # pair if it beat the step's own by the margin.
    with_anchors(data, "best", 0.05)
    assert data.anchor is not None
    for sid in np.unique(data.state_ids):
        idx = np.nonzero(data.state_ids == sid)[0]
        own = idx[~data.explored[idx]][0]
        top = idx[np.argmax(data.reward[idx])]
        improves = data.coverage_after[own] < 0.95 and \
            data.reward[top] >= data.reward[own] + 0.05
        want = data.action[top] if improves else data.action[own]
        assert np.allclose(data.anchor[idx], want)
    with_anchors(data, "parent", 0.05)
    assert np.allclose(data.anchor, data.policy_action) and anchored_share(data) == 0.0
