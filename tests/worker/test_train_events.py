"""A train job's event stream carries the losses of each epoch as it finishes."""

from __future__ import annotations

import threading
import time

import httpx

from flatcell.db.models import Job, JobStatus
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from tests.worker.test_evaluate_e2e import read_events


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
        time.sleep(1.0)
        with db.session(write=True) as s:
            row = s.get(Job, job_id)
            assert row is not None
            row.status, row.progress_done, row.result = JobStatus.succeeded, 4, {"policy": "x"}

    threading.Thread(target=finish).start()
    events = read_events(as_role["supervisor"], f"/api/jobs/{job_id}/events")
    progress = [d for name, d in events if name == "progress"]
    assert progress[0]["latest"] == latest
    assert "latest" not in progress[-1]  # finished: the result replaced it
    assert events[-1][0] == "end" and events[-1][1]["result"] == {"policy": "x"}
