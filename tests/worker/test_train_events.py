"""A train job's event stream carries the losses of each epoch as it finishes."""

from __future__ import annotations

import json

import httpx

from flatcell.db.models import Job, JobStatus
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from tests.helpers import PATIENCE_S


def test_progress_events_of_a_train_job_carry_the_latest_losses(
        as_role: dict[str, httpx.Client], db: Database) -> None:
    with db.session(write=True) as s:
        job = create_job(s, "train", {"pn_epochs": 2, "an_epochs": 2, "proj_from_epoch": 2},
                         created_by=None)[0]
        job.status, job.progress_done = JobStatus.running, 1
        latest = {"network": "pn", "epoch": 1, "epochs": 2, "train_loss": 0.51, "val_loss": 0.6}
        job.result = {"latest": latest}  # as worker/training.py writes it after an epoch
        job_id = job.id

    def finish() -> None:
        with db.session(write=True) as s:
            row = s.get(Job, job_id)
            assert row is not None
            row.status, row.progress_done, row.result = JobStatus.succeeded, 4, {"policy": "x"}

    # The job finishes once the stream has shown it running (not after a guessed pause, which a
    # slow machine can outlast before the first event is sent).
    events: list[tuple[str, dict]] = []
    name = None
    with as_role["supervisor"].stream("GET", f"/api/jobs/{job_id}/events",
                                      timeout=PATIENCE_S) as r:
        assert r.status_code == 200
        for line in r.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and name:
                events.append((name, json.loads(line.split(":", 1)[1])))
                if name == "progress" and len(events) == 1:  # the first: still running
                    finish()
                if name == "end":
                    break
    progress = [d for name, d in events if name == "progress"]
    assert progress[0]["latest"] == latest
    assert "latest" not in progress[-1]  # finished: the result replaced it
    assert events[-1][0] == "end" and events[-1][1]["result"] == {"policy": "x"}
