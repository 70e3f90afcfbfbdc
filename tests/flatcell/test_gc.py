"""Retention (flatcell.gc) on a real database and real files: what goes, and what never does."""

from __future__ import annotations

import datetime as dt
import os
import time

import pytest

from flatcell.db.models import JobStatus, utcnow
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.gc import PeriodicCollector, collect, parse_age
from flatcell.storage import Store
from tests.disk_helpers import make_job, make_trial, stored
from tests.helpers import PATIENCE_S

DAY = dt.timedelta(days=1)


def test_gc_frees_only_finished_old_trials(db: Database, store: Store) -> None:
    old = utcnow() - 40 * DAY
    # A running job: its running trial (resumed from its last snapshot on a takeover) and its
    # finished trial, both old, stay whole.
    running_job = make_job(db, JobStatus.running)
    live = make_trial(db, store, running_job, index=0, status="running", created_at=old)
    done_in_running = make_trial(db, store, running_job, index=1, finished_at=old)
    # A queued job (a retry) with a trial from an earlier attempt.
    queued_job = make_job(db, JobStatus.queued)
    queued = make_trial(db, store, queued_job, finished_at=old, status="failed")
    # A failed job whose trial never finished: still "running", so kept.
    failed_job = make_job(db, JobStatus.failed, finished_at=old)
    interrupted = make_trial(db, store, failed_job, status="running", created_at=old)
    # A finished shard of a parent still running.
    parent = make_job(db, JobStatus.running)
    shard = make_job(db, JobStatus.succeeded, finished_at=old, parent_id=parent)
    shard_trial = make_trial(db, store, shard, finished_at=old)
    # The one to free: a succeeded job's done trial, 40 days old.
    gone_job = make_job(db, JobStatus.succeeded, finished_at=old)
    gone = make_trial(db, store, gone_job, finished_at=old, steps=4)
    kept = [live, done_in_running, queued, interrupted, shard_trial]

    now = utcnow()  # one clock for both runs: each would read its own, a second apart or not
    dry = collect(db, store, 7 * DAY, dry_run=True, now=now)
    assert (dry.trials, dry.step_states, dry.replay_files) == (1, 4, 4)
    assert dry.step_state_bytes == gone.state_bytes
    assert dry.replay_bytes == gone.replay_bytes
    assert all(p.exists() for p in gone.replay_paths)  # a dry run removes nothing
    assert all(has for has, _ in stored(db, gone.trial_id))

    report = collect(db, store, 7 * DAY, now=now)
    assert report.as_dict() | {"seconds": 0} == dry.as_dict() | {"seconds": 0, "dry_run": False}
    assert report.bytes_freed == gone.state_bytes + gone.replay_bytes
    assert report.errors == []
    assert stored(db, gone.trial_id) == [(False, None)] * 4
    assert not any(p.exists() for p in gone.replay_paths)
    assert not (store.root / "replays" / f"trial{gone.trial_id}").exists()
    for made in kept:
        assert all(has and rel for has, rel in stored(db, made.trial_id)), made
        assert all(p.exists() for p in made.replay_paths), made

    again = collect(db, store, 7 * DAY)
    assert (again.trials, again.bytes_freed) == (0, 0)


def test_retention_boundary(db: Database, store: Store) -> None:
    now = utcnow()
    job = make_job(db, JobStatus.succeeded, finished_at=now - 30 * DAY)
    just_past = make_trial(db, store, job, index=0, finished_at=now - 7 * DAY - dt.timedelta(
        seconds=1))
    at_cutoff = make_trial(db, store, job, index=1, finished_at=now - 7 * DAY)
    just_inside = make_trial(db, store, job, index=2, finished_at=now - 7 * DAY + dt.timedelta(
        seconds=1))
    # No finished_at of its own: the job's (30 days ago) counts.
    by_job = make_trial(db, store, job, index=3, finished_at=None, created_at=now)

    report = collect(db, store, parse_age("7d"), now=now)
    assert report.trials == 2
    assert stored(db, just_past.trial_id)[0] == (False, None)
    assert stored(db, by_job.trial_id)[0] == (False, None)
    for made in (at_cutoff, just_inside):  # strictly older than the cutoff goes
        assert all(has and rel for has, rel in stored(db, made.trial_id))
        assert all(p.exists() for p in made.replay_paths)

    # A retention of 0 takes every finished trial.
    assert collect(db, store, dt.timedelta(0), now=now + dt.timedelta(seconds=2)).trials == 2


def test_orphan_replay_folders_go_once_old(db: Database, store: Store) -> None:
    old_dir = store.root / "replays" / "trial9001"
    new_dir = store.root / "replays" / "trial9002"
    for d in (old_dir, new_dir):
        d.mkdir(parents=True)
        (d / "step0.npz").write_bytes(b"x" * 1234)
    past = time.time() - 40 * 86400
    os.utime(old_dir / "step0.npz", (past, past))
    os.utime(old_dir, (past, past))
    (store.root / "replays" / "notes.txt").write_text("not a trial folder")

    report = collect(db, store, 7 * DAY)
    assert (report.orphan_replay_dirs, report.replay_files, report.replay_bytes) == (1, 1, 1234)
    assert not old_dir.exists() and new_dir.exists()
    assert (store.root / "replays" / "notes.txt").exists()


def test_many_trials_go_in_batches(db: Database, store: Store) -> None:
    from flatcell import gc

    old = utcnow() - 40 * DAY
    job = make_job(db, JobStatus.succeeded, finished_at=old)
    made = [make_trial(db, store, job, index=i, finished_at=old, steps=1, replay_kb=1)
            for i in range(gc.BATCH_TRIALS + 5)]
    dry = collect(db, store, DAY, dry_run=True)  # pages past the first batch without writing
    assert dry.trials == len(made)
    assert collect(db, store, DAY).trials == len(made)
    assert all(stored(db, m.trial_id) == [(False, None)] for m in made)


def test_periodic_collector(db: Database, store: Store) -> None:
    old = utcnow() - 40 * DAY
    made = make_trial(db, store, make_job(db, JobStatus.cancelled, finished_at=old),
                      finished_at=old)
    collector = PeriodicCollector(db, store, interval_s=0.05, retention=DAY)
    collector.start()
    try:
        deadline = time.monotonic() + PATIENCE_S
        while collector.last is None or collector.last.trials == 0:
            if collector.last is not None and collector.last.errors:
                pytest.fail(str(collector.last.errors))
            assert time.monotonic() < deadline, "the collector did not run"
            time.sleep(0.02)
    finally:
        collector.stop()
    assert stored(db, made.trial_id) == [(False, None)] * 3


@pytest.mark.parametrize(("text", "seconds"), [
    ("7d", 7 * 86400), ("12h", 43200), ("90m", 5400), ("30s", 30), ("2w", 14 * 86400),
    ("1.5d", 1.5 * 86400), (" 0d ", 0), ("3D", 3 * 86400),
])
def test_parse_age(text: str, seconds: float) -> None:
    assert parse_age(text).total_seconds() == seconds


@pytest.mark.parametrize("text", ["banana", "", "7", "d", "-3d", "7 days", "1e3d", "7dd",
                                  "99999999w"])
def test_parse_age_refuses(text: str) -> None:
    with pytest.raises(InvalidInput, match="--older-than"):
        parse_age(text)


def test_vacuum_gives_freed_pages_back(db: Database, store: Store) -> None:
    from sqlalchemy import update

    from flatcell.db.models import Job
    from flatcell.errors import Conflict
    from flatcell.gc import vacuum
    from flatcell.usage import database_free_bytes

    old = utcnow() - 40 * DAY
    job = make_job(db, JobStatus.succeeded, finished_at=old)
    for i in range(40):  # 40 trials × 3 snapshots of ~10 kB
        make_trial(db, store, job, index=i, finished_at=old, replay_kb=1)
    running = make_job(db, JobStatus.running)
    assert collect(db, store, DAY).step_state_bytes > 1_000_000
    assert (database_free_bytes(db) or 0) > 800_000  # freed inside the file, not on disk
    with pytest.raises(Conflict, match="1 job\\(s\\) running"):
        vacuum(db)
    with db.session(write=True) as s:
        s.execute(update(Job).where(Job.id == running).values(status=JobStatus.succeeded))
    before, after = vacuum(db)
    assert before - after > 800_000
    assert database_free_bytes(db) == 0
