"""A worker outlives a database that stays locked past every retry (another process's long
write), and `flatcell up` starts again a worker that died anyway."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from sqlalchemy import select

from bench.server import free_port
from flatcell.config import Settings
from flatcell.db.models import Job, WorkerRow
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from tests.helpers import child_env, hold_sqlite_write_lock
from tests.worker.helpers import start_worker, stop, wait_for

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(300)]


def worker_rows(db: Database) -> list[WorkerRow]:
    with db.session() as s:
        return list(s.scalars(select(WorkerRow)))


def test_a_worker_outlives_a_lock_held_past_all_its_retries(
        settings: Settings, db: Database, tmp_path: Path) -> None:
    # Retries that give up within half a second, so the lock outlasts them many times over.
    tight = {"FLATCELL_SQLITE_BUSY_TIMEOUT_MS": "100", "FLATCELL_DB_RETRIES": "1",
             "FLATCELL_VIEWER_ENABLED": "false"}
    log = tmp_path / "worker.log"
    worker = start_worker(settings, env=tight, log=log)
    try:
        wait_for(lambda: worker_rows(db), 120, "the worker to register")
        hold_sqlite_write_lock(settings.data_dir / "flatcell.db", 4.0).join()
        assert worker.poll() is None, log.read_text()  # alive: it waited and asked again
        assert "the database is busy" in log.read_text()
        with db.session(write=True) as s:
            job_id = create_job(s, "flatten", {"policy": "random", "trials": 1, "max_ops": 1},
                                created_by=None)[0].id

        def finished() -> bool:
            with db.session() as s:
                job = s.get(Job, job_id)
                assert job is not None
                return job.status.finished

        wait_for(finished, 180, "the job queued after the lock to run")
    finally:
        stop(worker)


def test_up_restarts_a_worker_that_was_killed(settings: Settings, tmp_path: Path,
                                              db: Database) -> None:
    env = child_env(settings.data_dir, MUJOCO_GL="egl", FLATCELL_API_PORT=str(free_port()),
                    FLATCELL_VIEWER_ENABLED="false")
    out = tmp_path / "up.log"
    with out.open("wb") as f:
        up = subprocess.Popen([sys.executable, "-m", "cli", "up", "--workers", "1"], env=env,
                              stdout=f, stderr=f)
    try:
        first = wait_for(lambda: worker_rows(db), 120, "the first worker to register")
        pid = first[0].pid  # type: ignore[index]
        assert pid in {c.pid for c in psutil.Process(up.pid).children()}
        os.kill(pid, signal.SIGKILL)
        wait_for(lambda: [w for w in worker_rows(db) if w.pid != pid], 120,
                 "a new worker to register")
        text = out.read_text()
        assert f"(pid {pid}) was killed by signal 9" in text and "restarted" in text
    finally:
        up.send_signal(signal.SIGINT)
        try:
            up.wait(timeout=30)
        except subprocess.TimeoutExpired:
            up.kill()
            up.wait()
