"""One job over many workers: shards any worker claims, a job that reads as one."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from flatcell.config import Settings
from flatcell.db.models import EvaluationRow, Job, JobRun, JobStatus, Trial
from flatcell.db.session import Database
from flatcell.jobs.service import cancel_job, claim, create_job
from tests.worker.helpers import start_worker, stop
from worker.runner import Worker

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(240)]


def submit(db: Database, kind: str, shard_trials: int, **params: object) -> int:
    with db.session(write=True) as s:
        return create_job(s, kind, params, created_by=None, shard_trials=shard_trials)[0].id


def quiet(settings: Settings) -> Settings:
    """Without the worker's 3-D viewer, which these tests do not look at."""
    return settings.model_copy(update={"viewer_enabled": False})


def trials_of(db: Database, job_id: int) -> list[tuple[int, str, int, bool | None, int]]:
    with db.session() as s:
        return [(t.index, t.policy, t.seed, t.success, t.operations) for t in s.scalars(
            select(Trial).where(Trial.job_id == job_id).order_by(Trial.index))]


def test_a_job_of_more_trials_than_a_shard_is_queued_as_shards(db: Database) -> None:
    job_id = submit(db, "flatten", 4, policy="random", trials=10, max_ops=1)
    with db.session() as s:
        parent = s.get(Job, job_id)
        assert parent is not None and parent.shards == 3 and parent.progress_total == 10
        shards = list(s.scalars(select(Job).where(Job.parent_id == job_id).order_by(Job.id)))
    assert [c.shard_range for c in shards] == [[0, 4], [4, 8], [8, 10]]
    assert [c.progress_total for c in shards] == [4, 4, 2]
    with db.session(write=True) as s:  # workers claim shards, never the parent
        claimed = [claim(s, f"w{i}", lease_s=5) for i in range(4)]
    assert [c.id if c else None for c in claimed] == [*(c.id for c in shards), None]
    with db.session() as s:
        assert s.get(Job, job_id).status == JobStatus.running  # type: ignore[union-attr]
    small = submit(db, "flatten", 4, policy="random", trials=4, max_ops=1)
    with db.session() as s:
        assert s.get(Job, small).shards == 0  # type: ignore[union-attr]


def test_two_workers_share_an_evaluation_and_it_reads_as_if_one_had_run_it(
        settings: Settings, db: Database, tmp_path: Path) -> None:
    params = {"policies": ["random", "wrinkle"], "seed_list": "table2", "seeds": 2, "max_ops": 1}
    whole = submit(db, "evaluate", 0, **params)
    Worker(quiet(settings), lease_s=5).run(max_jobs=1, exit_when_idle=True)
    sharded = submit(db, "evaluate", 1, **params)  # a shard per trial
    workers = [start_worker(settings, once=True, log=tmp_path / f"w{i}.log", viewer=False)
               for i in range(2)]
    try:
        for w in workers:
            w.wait(timeout=200)
    finally:
        for w in workers:
            stop(w)
    with db.session() as s:
        a, b = s.get(Job, whole), s.get(Job, sharded)
        assert a is not None and b is not None
        assert b.status == JobStatus.succeeded, (tmp_path / "w0.log").read_text()[-2000:]
        assert b.shards == 4 and (b.progress_done, b.progress_total) == (4, 4)
        assert b.result == {"rows": [{**r} for r in a.result["rows"]]}  # type: ignore[index]
        rows = {(r.policy, r.trials, r.final_success_rate, r.mean_operations)
                for r in s.scalars(select(EvaluationRow).where(EvaluationRow.job_id == sharded))}
        shard_ids = [c.id for c in s.scalars(select(Job).where(Job.parent_id == sharded))]
        runs = list(s.scalars(select(JobRun).where(JobRun.job_id.in_(shard_ids))))
    assert trials_of(db, sharded) == trials_of(db, whole)  # every trial once, the same ones
    assert len(rows) == 2 and {r[1] for r in rows} == {2}
    assert len({r.worker_id for r in runs}) == 2  # both workers took shards
    with db.session() as s:
        listed = [j.id for j in s.scalars(select(Job).where(Job.parent_id.is_(None)))]
    assert sharded in listed and not set(shard_ids) & set(listed)


def test_cancelling_a_sharded_job_cancels_its_shards(settings: Settings, db: Database) -> None:
    job_id = submit(db, "flatten", 2, policy="random", trials=6, max_ops=1)
    with db.session(write=True) as s:
        running = claim(s, "w0", lease_s=5)
        assert running is not None and running.parent_id == job_id
    with db.session(write=True) as s:
        cancel_job(s, job_id)
    with db.session() as s:
        shards = {c.id: c for c in s.scalars(select(Job).where(Job.parent_id == job_id))}
        parent = s.get(Job, job_id)
        assert parent is not None and parent.status == JobStatus.running  # one still runs
        assert shards[running.id].cancel_requested
        assert [c.status for i, c in sorted(shards.items()) if i != running.id] == [
            JobStatus.cancelled, JobStatus.cancelled]
    from flatcell.jobs.service import finish, finish_parent

    with db.session(write=True) as s:
        assert finish(s, running.id, "w0", JobStatus.cancelled)
        finish_parent(s, running.id)
    with db.session() as s:
        assert s.get(Job, job_id).status == JobStatus.cancelled  # type: ignore[union-attr]


def test_a_worker_takes_only_the_kinds_it_declares(settings: Settings, db: Database) -> None:
    gen = submit(db, "generate", 0, count=1, seed_start=900)
    flat = submit(db, "flatten", 0, policy="random", trials=1, max_ops=1)
    assert Worker(quiet(settings), lease_s=5, kinds=("flatten",)).run(exit_when_idle=True) == 1
    with db.session() as s:
        assert s.get(Job, flat).status == JobStatus.succeeded  # type: ignore[union-attr]
        assert s.get(Job, gen).status == JobStatus.queued  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="unknown job kinds"):
        Worker(settings, kinds=("rl-but-misspelt",))
