"""Real workers: worker processes for the fault tests, and a job run by an in-process worker."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from flatcell.config import Settings
from flatcell.db.models import JobStatus
from flatcell.db.session import Database
from flatcell.jobs.service import claim, create_job, get_job
from tests.helpers import child_env, share_sim_library
from worker.runner import Worker


def run_job(settings: Settings, db: Database, kind: str, params: dict) -> int:
    """Create a job, claim it for an in-process worker and run it; it must succeed."""
    share_sim_library(settings.data_dir)
    with db.session(write=True) as s:
        job_id = create_job(s, kind, params, created_by=None)[0].id
    w = Worker(settings, worker_id="test-worker")
    try:
        with w.db.session(write=True) as s:
            claim(s, w.id, lease_s=30, job_id=job_id)
        status = w.run_job(job_id)
    finally:
        w.close()
    with db.session() as s:
        job = get_job(s, job_id)
        assert status == JobStatus.succeeded, job.error
    return job_id


def start_worker(settings: Settings, *, lease_s: float = 2.0, once: bool = False,
                 log: Path | None = None, data_dir: Path | None = None,
                 env: dict[str, str] | None = None,
                 viewer: bool = True) -> subprocess.Popen[bytes]:
    """A worker on the settings' database; with ``data_dir``, a worker of another host (its own
    data dir, the same database); ``env``: more settings. ``viewer=False``: without its 3-D
    viewer (a viser server fed the cell's frames: CPU-seconds that a test of something else
    need not spend)."""
    share_sim_library(data_dir or settings.data_dir)
    env = child_env(data_dir or settings.data_dir, MUJOCO_GL="egl",
                    **({} if viewer else {"FLATCELL_VIEWER_ENABLED": "false"}), **(env or {}))
    if data_dir is not None:
        env["FLATCELL_DATABASE_URL"] = settings.database_url
    args = [sys.executable, "-m", "cli", "worker", "--lease-s", str(lease_s)]
    if once:
        args.append("--once")
    if log is None:
        return subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    with open(log, "ab") as out:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(args, env=env, stdout=out, stderr=out)


def wait_for(check: Callable[[], object], timeout: float, what: str, every: float = 0.05) -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
