"""A real worker process hosts its 3-D viewer: it registers the address with its heartbeat,
records every operation for replay, and plays a replay when the database asks it to."""

from __future__ import annotations

from pathlib import Path

import httpx
import numpy as np
import pytest
from sqlalchemy import select, update

from flatcell.config import Settings
from flatcell.db.models import JobStatus, Step, Trial, WorkerRow
from flatcell.db.session import Database
from sim.replay import load_frames
from tests.helpers import PATIENCE_S
from tests.worker.helpers import start_worker, stop, wait_for
from tests.worker.test_worker_faults import job, submit

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(240)]


def test_a_flatten_job_is_recorded_and_replayed_by_the_workers_viewer(
        settings: Settings, db: Database, tmp_path: Path) -> None:
    log = tmp_path / "worker.log"
    worker = start_worker(settings, log=log)
    try:
        def registered() -> WorkerRow | None:
            with db.session() as s:
                return s.scalars(select(WorkerRow).where(WorkerRow.viewer_url.is_not(None))).first()
        row = wait_for(registered, PATIENCE_S, "the worker's viewer address")
        assert isinstance(row, WorkerRow) and row.viewer_url.startswith("http://127.0.0.1:")
        page = httpx.get(row.viewer_url + "/", timeout=30)
        assert page.status_code == 200 and "<title>Viser</title>" in page.text

        job_id = submit(db, "flatten", policy="random", trials=1, max_ops=2, seed_start=3)
        wait_for(lambda: job(db, job_id).status.finished, 120, "the flatten job", every=0.2)
        assert job(db, job_id).status is JobStatus.succeeded, log.read_text()[-3000:]
        with db.session() as s:
            trial = s.scalars(select(Trial).where(Trial.job_id == job_id)).one()
            steps = list(s.scalars(select(Step).where(Step.trial_id == trial.id)
                                   .order_by(Step.index)))
        assert steps and all(st.replay_file for st in steps)
        for st in steps:
            frames = load_frames(settings.data_dir / st.replay_file)
            phases = [f.phase for i, f in enumerate(frames)
                      if i == 0 or f.phase != frames[i - 1].phase]
            assert phases == ["idle", "start", "press", "pull", "release", "settle", "idle"]
            assert [f.t for f in frames] == sorted(f.t for f in frames)
            assert max(f.force_n for f in frames) <= (st.peak_force_n or 0.0) + 1e-3
            assert np.isfinite(frames[-1].cloth).all()

        with db.session(write=True) as s:  # what POST /api/workers/{id}/replay writes
            s.execute(update(WorkerRow).where(WorkerRow.id == row.id).values(
                replay_trial_id=trial.id, replay_step_index=None, replay_seq=1))
        wait_for(lambda: f"replaying trial {trial.id} ({len(steps)} steps)" in log.read_text(),
                 PATIENCE_S, "the replay to start")

        def replaying() -> int | None:
            with db.session() as s:
                return s.get(WorkerRow, row.id).replay_trial_id  # type: ignore[union-attr]
        assert replaying() == trial.id  # what GET /api/workers shows the dashboard
        # When it has played, the worker says so: the row no longer names a replay.
        wait_for(lambda: replaying() is None, PATIENCE_S, "the replay to end")
    finally:
        stop(worker)
    with db.session() as s:  # a stopped worker leaves no address behind to proxy to
        assert s.get(WorkerRow, row.id) is None
