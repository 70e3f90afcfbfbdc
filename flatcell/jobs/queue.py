"""The job queue in the database: enqueue (idempotent, sharded), claim with a lease,
heartbeat, cancel, finish.

Claiming selects with FOR UPDATE SKIP LOCKED, which PostgreSQL honours and SQLite ignores: on
SQLite the write transaction's BEGIN IMMEDIATE already serialises claimers. A lease that is not
renewed expires, and the next claimer takes the job over (it resumes from its stored steps).
Idempotency-Keys are scoped per creator: the same key string from two clients names two jobs.

Who may see or change which job, and how big a job may be: flatcell.jobs.access; a job created
from a request (its params, the checks against the database, access, then this queue):
flatcell.jobs.service.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from collections.abc import Callable

from sqlalchemy import func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.db.models import Job, JobRun, JobStatus, Trial, utcnow
from flatcell.errors import Conflict, InvalidInput
from flatcell.jobs.params import INTERNAL_KINDS


def request_hash(kind: str, params: dict) -> str:
    return hashlib.sha256(json.dumps([kind, params], sort_keys=True).encode()).hexdigest()


def replayed(session: Session, owner: int | None, idempotency_key: str | None,
             digest: str) -> Job | None:
    """The creator's job under this Idempotency-Key, if the same body made it; InvalidInput
    for a key used with another body (or of the wrong length)."""
    if idempotency_key is None:
        return None
    if not 1 <= len(idempotency_key) <= 128:
        raise InvalidInput("Idempotency-Key must be 1 to 128 characters")
    existing = _by_key(session, owner, idempotency_key)
    if existing is not None and existing.request_hash != digest:
        raise InvalidInput("this Idempotency-Key was used for a different job body; "
                           "use a new key for a new job")
    return existing


def enqueue(session: Session, kind: str, params: dict, *, digest: str, owner: int | None,
            idempotency_key: str | None, priority: int, total: int,
            shard_trials: int = 0) -> tuple[Job, bool]:
    """Queue a job of ``total`` units (its params validated, as stored). With
    ``shard_trials``, one of more trials than that is queued as shards of that many (child
    jobs any worker claims): the parent is never claimed and finishes with its last shard
    (`finish_parent`). (the winner, False) when a concurrent request with the same
    Idempotency-Key and body was first."""
    job = Job(kind=kind, params=params, request_hash=digest, idempotency_key=idempotency_key,
              created_by=owner, priority=priority, progress_total=total, status=JobStatus.queued)
    try:
        with session.begin_nested():
            session.add(job)
            session.flush()
            _shard(session, job, shard_trials)
    except IntegrityError:  # a concurrent request with the same key won
        existing = _by_key(session, owner, idempotency_key) if idempotency_key else None
        if existing is None or existing.request_hash != digest:
            raise
        return existing, False
    return job, True


URGENT_PRIORITY = 100  # internal jobs: a worker runs them before, and between, any other work


def queue_internal(session: Session, kind: str, params: dict, *,
                   created_by: int | None = None) -> Job:
    """Queue a job of an internal kind (flatcell.jobs.params.INTERNAL_KINDS) at the urgent
    priority: workers claim it first, and a busy worker runs it between two operations."""
    typed = INTERNAL_KINDS[kind].model_validate(params)
    clean = typed.model_dump(mode="json")
    job = Job(kind=kind, params=clean, request_hash=request_hash(kind, clean),
              created_by=created_by, priority=URGENT_PRIORITY, progress_total=typed.units(),
              status=JobStatus.queued)
    session.add(job)
    session.flush()
    return job


def urgent_waiting(session: Session, kinds: tuple[str, ...]) -> bool:
    """Is an internal job queued (a cheap read, before a worker takes the write lock)?"""
    return session.scalar(select(Job.id).where(Job.status == JobStatus.queued,
                                               Job.kind.in_(kinds),
                                               Job.cancel_requested.is_(False)).limit(1)) \
        is not None


def _shard(session: Session, job: Job, size: int) -> None:
    n = job.progress_total
    if size <= 0 or n <= size:
        return
    ranges = [(a, min(a + size, n)) for a in range(0, n, size)]
    job.shards = len(ranges)
    session.add_all(Job(kind=job.kind, params=job.params, request_hash=job.request_hash,
                        created_by=job.created_by, priority=job.priority, progress_total=b - a,
                        status=JobStatus.queued, parent_id=job.id, shard_range=[a, b])
                    for a, b in ranges)
    session.flush()


def finished_trials(session: Session, job_id: int) -> int:
    return int(session.scalar(select(func.count(Trial.id)).where(
        Trial.job_id == job_id, Trial.status != "running")) or 0)


def _by_key(session: Session, owner: int | None, key: str) -> Job | None:
    """The creator's job under this Idempotency-Key (== None compiles to IS NULL)."""
    return session.scalar(select(Job).where(Job.created_by == owner,
                                            Job.idempotency_key == key))


def cancel(session: Session, job: Job) -> Job:
    """Queued jobs cancel at once; running ones at their worker's next check (under 1 s); a
    sharded job cancels every shard and ends with the last one."""
    if job.status.finished:
        raise Conflict(f"job {job.id} already {job.status.value}")
    job.cancel_requested = True
    if job.shards:  # every shard; the parent ends with the last one
        for child in session.scalars(select(Job).where(Job.parent_id == job.id)):
            if not child.status.finished:
                child.cancel_requested = True
                if child.status == JobStatus.queued:
                    child.status = JobStatus.cancelled
                    child.finished_at = utcnow()
        session.flush()
        finish_parent(session, job.id)
    elif job.status == JobStatus.queued:
        job.status = JobStatus.cancelled
        job.finished_at = utcnow()
    return job


def claim(session: Session, worker_id: str, *, lease_s: float,
          kinds: tuple[str, ...] | None = None, job_id: int | None = None) -> Job | None:
    """Take the oldest queued job, or one whose worker's lease ran out; None if there is none."""
    now = utcnow()
    query = (
        select(Job)
        .where(or_(Job.status == JobStatus.queued,
                   (Job.status == JobStatus.running) & (Job.lease_expires_at < now)),
               Job.cancel_requested.is_(False), Job.shards == 0)
        .order_by(Job.priority.desc(), Job.id)
        .limit(1)
        .with_for_update(skip_locked=True)
    )
    if kinds:
        query = query.where(Job.kind.in_(kinds))
    if job_id is not None:
        query = query.where(Job.id == job_id)
    job = session.scalar(query)
    if job is None:
        return None
    if job.status == JobStatus.running and job.worker_id:
        session.execute(update(JobRun).where(JobRun.job_id == job.id, JobRun.ended_at.is_(None))
                        .values(ended_at=now, outcome="lost"))
    job.status = JobStatus.running
    job.worker_id = worker_id
    job.lease_expires_at = now + dt.timedelta(seconds=lease_s)
    job.attempts += 1
    job.started_at = job.started_at or now
    session.add(JobRun(job_id=job.id, worker_id=worker_id, started_at=now))
    if job.parent_id is not None:
        session.execute(update(Job).where(Job.id == job.parent_id, Job.status == JobStatus.queued)
                        .values(status=JobStatus.running, started_at=now))
    session.flush()
    return job


def heartbeat(session: Session, job_id: int, worker_id: str, *,
              lease_s: float) -> tuple[bool, bool]:
    """Renew the lease; returns (still ours, cancel requested)."""
    job = session.get(Job, job_id, populate_existing=True)
    if job is None or job.worker_id != worker_id or job.status != JobStatus.running:
        return False, bool(job and job.cancel_requested)
    job.lease_expires_at = utcnow() + dt.timedelta(seconds=lease_s)
    return True, job.cancel_requested


def finish(session: Session, job_id: int, worker_id: str, status: JobStatus, *,
           error: str | None = None, result: dict | None = None) -> bool:
    """Record the end of a job, if this worker still holds it."""
    job = session.get(Job, job_id, populate_existing=True)
    if job is None or job.worker_id != worker_id:
        return False
    now = utcnow()
    job.status = status
    job.finished_at = now
    job.error = error[:4000] if error else None
    job.lease_expires_at = None
    if result is not None:
        job.result = result
    session.execute(update(JobRun).where(JobRun.job_id == job_id, JobRun.worker_id == worker_id,
                                         JobRun.ended_at.is_(None))
                    .values(ended_at=now, outcome=status.value))
    return True


def finish_parent(session: Session, job_id: int,
                  finalize: Callable[[Session, Job], dict] | None = None) -> Job | None:
    """If ``job_id`` (a shard, or the parent) leaves its parent with every shard finished,
    finish the parent: failed if a shard failed, cancelled if one was, else succeeded with
    ``finalize``'s result. The parent row is locked first, so the last shard to finish does it
    exactly once, on PostgreSQL as on SQLite."""
    job = session.get(Job, job_id)
    if job is None or (job.parent_id is None and not job.shards):
        return None  # an ordinary job: nothing to lock
    parent_id = job.parent_id if job.parent_id is not None else job_id
    parent = session.scalar(select(Job).where(Job.id == parent_id).with_for_update())
    if parent is None or not parent.shards or parent.status.finished:
        return None
    unfinished = session.scalar(select(func.count(Job.id)).where(
        Job.parent_id == parent.id, Job.status.in_((JobStatus.queued, JobStatus.running))))
    if unfinished:
        return None
    children = list(session.scalars(select(Job).where(Job.parent_id == parent.id)
                                    .order_by(Job.id)))
    failed = [c for c in children if c.status == JobStatus.failed]
    if failed:
        parent.status = JobStatus.failed
        parent.error = "; ".join(f"shard {c.shard_range}: {(c.error or '')[:300]}"
                                 for c in failed)[:4000]
    elif any(c.status == JobStatus.cancelled for c in children):
        parent.status = JobStatus.cancelled
    else:
        parent.status = JobStatus.succeeded
        parent.result = finalize(session, parent) if finalize else None
    parent.progress_done = finished_trials(session, parent.id)
    parent.finished_at = utcnow()
    return parent


def set_progress(session: Session, job_id: int, done: int, total: int | None = None) -> None:
    values: dict[str, int] = {"progress_done": done}
    if total is not None:
        values["progress_total"] = total
    session.execute(update(Job).where(Job.id == job_id).values(**values))


def count_jobs(session: Session, status: JobStatus | None = None) -> int:
    q = select(func.count(Job.id))
    if status is not None:
        q = q.where(Job.status == status)
    return int(session.scalar(q) or 0)
