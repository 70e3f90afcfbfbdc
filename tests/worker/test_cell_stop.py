"""A supervisor's stop reaches a running worker: its cell halts, the job is cancelled, and the
worker acknowledges the stop with the job it was running."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from flatcell.config import Settings
from flatcell.db.models import CellStopAck, Job, JobStatus, Step, Trial, WorkerRow
from flatcell.db.session import Database
from tests.conftest import Keys
from tests.helpers import PATIENCE_S, client, running_server
from tests.worker.helpers import start_worker, stop, wait_for

pytestmark = pytest.mark.timeout(300)


def test_stop_halts_a_running_flatten_and_cancels_its_job(settings: Settings, db: Database,
                                                          keys: Keys, tmp_path: Path) -> None:
    worker = start_worker(settings, log=tmp_path / "w.log",
                          env={"FLATCELL_VIEWER_ENABLED": "false"})
    try:
        with running_server(settings) as base, client(base, keys.supervisor) as sup:
            job_id = sup.post("/api/jobs", json={"kind": "flatten", "params": {
                "policy": "random", "trials": 20, "max_ops": 5}}).json()["id"]

            def first_step() -> bool:
                with db.session() as s:
                    return s.scalar(select(Step.id).join(Trial).where(
                        Trial.job_id == job_id).limit(1)) is not None

            wait_for(first_step, 120, "the first step")
            with db.session() as s:
                (worker_id,) = s.scalars(select(WorkerRow.id)).all()
            r = sup.post("/api/cells/stop", json={"reason": "hand in the cell"})
            assert r.status_code == 202 and r.json()["workers"] == [worker_id]

            def job_ended() -> Job | None:
                with db.session() as s:
                    job = s.get(Job, job_id)
                    return job if job is not None and job.status.finished else None

            job = wait_for(job_ended, PATIENCE_S, "the job to end")
            assert job.status == JobStatus.cancelled  # type: ignore[attr-defined]
            with db.session() as s:
                ack = s.scalar(select(CellStopAck).where(CellStopAck.stop_id == r.json()["id"]))
                assert ack is not None and ack.worker_id == worker_id
                ran = s.get(Job, ack.job_id)  # the job, or the shard of it the worker ran
                assert ran is not None and job_id in (ran.id, ran.parent_id)
                trials = list(s.scalars(select(Trial).where(Trial.job_id == job_id)))
                stopped = s.scalars(select(Step.stop_reason).join(Trial).where(
                    Trial.job_id == job_id, Step.status != "ok")).all()
            assert len(trials) < 20  # it did not run on
            assert set(stopped) <= {"stopped"}  # an operation cut short says why
            listed = sup.get("/api/cells/stops").json()["data"][0]
            assert listed["created_by"] == "sam" and listed["acks"][0]["worker_id"] == worker_id
        assert worker.poll() is None  # the worker lives on for the next job
        assert "stopped by sam: hand in the cell" in (tmp_path / "w.log").read_text()
    finally:
        stop(worker)
