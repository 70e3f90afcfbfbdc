"""Fault tests with real worker processes on a real SQLite database."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import Job, JobRun, JobStatus, Step, Trial
from flatcell.db.session import Database
from flatcell.jobs.service import cancel_job, create_job
from tests.helpers import PATIENCE_S
from tests.worker.helpers import start_worker, stop, wait_for

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(240)]


def submit(db: Database, kind: str, **params: object) -> int:
    with db.session(write=True) as s:
        return create_job(s, kind, params, created_by=None)[0].id


def job(db: Database, job_id: int) -> Job:
    with db.session() as s:
        j = s.get(Job, job_id)
        assert j is not None
        return j


def steps_of(db: Database, job_id: int) -> dict[int, list[int]]:
    with db.session() as s:
        rows = s.execute(select(Trial.index, Step.index).join(Step, Step.trial_id == Trial.id)
                         .where(Trial.job_id == job_id).order_by(Trial.index, Step.index)).all()
    out: dict[int, list[int]] = {}
    for t, k in rows:
        out.setdefault(t, []).append(k)
    return out


def test_a_killed_worker_is_taken_over_by_another_host_and_no_step_is_lost_or_doubled(
    settings: Settings, db: Database, tmp_path: Path
) -> None:
    """A worker killed mid-trial, right after an unreachable step: the state a takeover resumes
    from is in the database, written for every step (an unreachable one too), so a worker with
    another data dir finishes that trial and the job's next one, each step once."""
    job_id = submit(db, "flatten", policy="random", trials=2, max_ops=3, seed_start=11,
                    fault={"trial": 0, "step": 1, "kind": "unreachable"})
    a = start_worker(settings, lease_s=2.0, log=tmp_path / "a.log", viewer=False)
    try:
        wait_for(lambda: len(steps_of(db, job_id).get(0, [])) >= 2, PATIENCE_S,
                 "the unreachable step", every=0.02)
        os.kill(a.pid, signal.SIGKILL)  # no cleanup, no final write: the lease just lapses
        a.wait()
    finally:
        stop(a)
    with db.session() as s:
        written = [(st.index, st.stop_reason == "unreachable", st.state is not None) for st in
                   s.scalars(select(Step).join(Trial).where(Trial.job_id == job_id)
                             .order_by(Step.index))]
    # a pull, then the unreachable step: killed right after it
    assert written == [(0, False, True), (1, True, True)], written
    killed_at = steps_of(db, job_id)
    other = tmp_path / "other-host"
    b = start_worker(settings, lease_s=2.0, log=tmp_path / "b.log", data_dir=other,
                     viewer=False)
    try:
        wait_for(lambda: job(db, job_id).status.finished, 150, "the job to finish")
    finally:
        stop(b)
    done = job(db, job_id)
    assert done.status == JobStatus.succeeded, (tmp_path / "b.log").read_text()[-3000:]
    assert done.attempts == 2
    final = steps_of(db, job_id)
    assert sorted(final) == [0, 1]
    for trial_index, idx in final.items():
        assert idx == list(range(len(idx))), f"trial {trial_index} steps {idx}"  # each once
    for trial_index, idx in killed_at.items():
        assert final[trial_index][: len(idx)] == idx  # what was written before the kill stayed
    with db.session() as s:
        runs = list(s.scalars(select(JobRun).where(JobRun.job_id == job_id).order_by(JobRun.id)))
        trial = s.scalar(select(Trial).where(Trial.job_id == job_id, Trial.index == 0))
        assert trial is not None
        steps = list(s.scalars(select(Step).where(Step.trial_id == trial.id)
                               .order_by(Step.index)))
    assert [r.outcome for r in runs] == ["lost", "succeeded"]
    assert runs[0].worker_id != runs[1].worker_id
    assert trial.status == "done" and trial.operations == len(steps) >= 3
    assert [st.status for st in steps[:2]] == ["ok", "failed"]
    assert all(st.status == "ok" for st in steps[2:])
    # The other host wrote the images of the steps it ran under its own data dir.
    assert all((other / "steps" / st.after_sha[:2] / f"{st.after_sha}.png").exists()
               for st in steps[2:] if st.after_sha)


def test_a_nan_marks_the_step_failed_and_the_job_carries_on(settings: Settings, db: Database,
                                                             tmp_path: Path) -> None:
    job_id = submit(db, "flatten", policy="random", trials=2, max_ops=2,
                    fault={"trial": 0, "step": 1})
    w = start_worker(settings, once=True, log=tmp_path / "w.log", viewer=False)
    try:
        w.wait(timeout=180)
    finally:
        stop(w)
    assert job(db, job_id).status == JobStatus.succeeded, (tmp_path / "w.log").read_text()[-3000:]
    with db.session() as s:
        rows = s.execute(select(Trial.index, Trial.status, Step.index, Step.status,
                                Step.stop_reason, Step.error)
                         .join(Step, Step.trial_id == Trial.id).where(Trial.job_id == job_id)
                         .order_by(Trial.index, Step.index)).all()
    first = [r for r in rows if r[0] == 0]
    assert [(r[2], r[3]) for r in first] == [(0, "ok"), (1, "failed")]
    assert first[1][4] == "unstable" and "NaN" in first[1][5]
    assert first[0][1] == "failed"
    second = [r for r in rows if r[0] == 1]
    assert second and all(r[3] == "ok" for r in second)  # the next trial ran normally


def test_cancel_stops_a_running_job_promptly(settings: Settings, db: Database,
                                           tmp_path: Path) -> None:
    """A cancel lands between two physics steps (about 0.2 s here: `flatcell bench queue`
    measures how soon): the trial running when it came is the last one the job started, not
    one of the 20 trials more. Counted in trials, not seconds, so a slow machine passes too."""
    job_id = submit(db, "flatten", policy="random", trials=20, max_ops=5)
    w = start_worker(settings, log=tmp_path / "w.log", viewer=False)
    try:
        wait_for(lambda: steps_of(db, job_id), PATIENCE_S, "the first step")
        with db.session(write=True) as s:
            cancel_job(s, job_id)
        running = max(steps_of(db, job_id))  # a trial may start between this and the cancel
        wait_for(lambda: job(db, job_id).status.finished, PATIENCE_S, "the cancel", every=0.02)
    finally:
        stop(w)
    assert job(db, job_id).status == JobStatus.cancelled
    stepped = steps_of(db, job_id)  # the trials that ran a step, by index
    assert max(stepped) <= running + 1 < 19, stepped


def test_two_workers_never_run_the_same_job(settings: Settings, db: Database,
                                            tmp_path: Path) -> None:
    ids = [submit(db, "generate", count=1, seed_start=100 + i) for i in range(4)]
    workers = [start_worker(settings, once=True, log=tmp_path / f"w{i}.log", viewer=False)
               for i in range(2)]
    try:
        for w in workers:
            w.wait(timeout=180)
    finally:
        for w in workers:
            stop(w)
    with db.session() as s:
        runs = s.execute(select(JobRun.job_id, func.count(), func.min(JobRun.worker_id))
                         .group_by(JobRun.job_id)).all()
        statuses = {j.id: j.status for j in s.scalars(select(Job))}
    assert {r[0] for r in runs} == set(ids)
    assert all(n == 1 for _, n, _ in runs)  # exactly one claim each
    assert len({w for *_, w in runs}) == 2  # and both workers did some
    assert set(statuses.values()) == {JobStatus.succeeded}
