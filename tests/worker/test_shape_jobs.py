"""Starts beyond the paper through the job queue: a trial on a cut piece records it, an
evaluation row keeps the piece and its worst trial's coverage change, and a flatten job stops a
trial its policy will not act on, in words."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from flatcell.config import Settings
from flatcell.db.models import EvaluationRow, Trial
from flatcell.db.session import Database
from tests.worker.helpers import run_job

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]


def test_a_circle_evaluation_records_its_piece_and_its_worst_change(  # type: ignore[no-untyped-def]
        settings: Settings, db: Database, as_role) -> None:
    job = run_job(settings, db, "evaluate", {"policies": ["wrinkle"], "seeds": 2, "max_ops": 1,
                                             "shape": "circle"})
    with db.session() as s:
        trials = list(s.scalars(select(Trial).where(Trial.job_id == job)))
        (row,) = s.scalars(select(EvaluationRow).where(EvaluationRow.job_id == job))
        assert {t.shape for t in trials} == {"circle"} and len(trials) == 2
        changes = [t.final_coverage - t.initial_coverage for t in trials]
        assert row.shape == "circle"
        assert row.worst_coverage_change == pytest.approx(min(changes))
    c = as_role["supervisor"]  # the job was queued by no key: a supervisor sees every job
    (api_row,) = c.get("/api/evaluations/table2", params={"shape": "circle"}).json()["data"]
    assert api_row["worst_coverage_change"] == pytest.approx(min(changes))
    assert c.get("/api/evaluations/table2", params={"shape": "square"}).json()["data"] == []
    trial = c.get(f"/api/trials/{trials[0].id}").json()
    assert trial["shape"] == "circle" and trial["tier"] == "buckles"


@pytest.mark.shipped
def test_a_flatten_trial_the_guard_will_not_act_on_is_stopped_in_words(
        settings: Settings, db: Database, monkeypatch: pytest.MonkeyPatch) -> None:
    from flatcell.policies import learned

    monkeypatch.setattr(learned, "GUARD_Q", 10.0)  # every pair "expected to lose coverage"
    job = run_job(settings, db, "flatten", {"policy": "learned/rl@2?guard=true", "trials": 1,
                                            "max_ops": 3, "seed_start": 5003})
    with db.session() as s:
        (trial,) = s.scalars(select(Trial).where(Trial.job_id == job))
        assert trial.status == "stopped" and trial.operations == 0 and trial.success is False
        assert trial.refusal is not None and trial.refusal.startswith("stopped: the critic")
        assert trial.final_coverage == trial.initial_coverage
