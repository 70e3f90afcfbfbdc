"""The job queue in the database: create (idempotent), claim with a lease, heartbeat, finish.

Claiming selects with FOR UPDATE SKIP LOCKED, which PostgreSQL honours and SQLite ignores: on
SQLite the write transaction's BEGIN IMMEDIATE already serialises claimers. A lease that is not
renewed expires, and the next claimer takes the job over (it resumes from its stored steps).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json

from sqlalchemy import func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.db.models import (
    Annotator,
    Job,
    JobRun,
    JobStatus,
    PolicyVersion,
    SeedList,
    TrainingMetric,
    utcnow,
)
from flatcell.errors import Conflict, InvalidInput, NotFound
from flatcell.jobs.params import LEARNED_PREFIX, parse_learned, validate_params


def request_hash(kind: str, params: dict) -> str:
    return hashlib.sha256(json.dumps([kind, params], sort_keys=True).encode()).hexdigest()


def total_units(kind: str, params: dict) -> int:
    """The progress denominator: images for generate/label-oracle, trials otherwise."""
    if kind in ("generate", "label-oracle"):
        return int(params["count"])
    if kind == "evaluate":
        return len(params["policies"]) * len(params["fabrics"]) * int(params.get("seeds") or 0)
    if kind == "train":
        return int(params["pn_epochs"]) + int(params["an_epochs"])
    return int(params["trials"])


def create_job(session: Session, kind: str, params: dict, *, created_by: Annotator | None,
               idempotency_key: str | None = None, priority: int = 0) -> tuple[Job, bool]:
    """Validate and queue a job. The same Idempotency-Key and body give the same job back."""
    clean = validate_params(kind, params)
    for name in [clean.get("policy"), *clean.get("policies", [])]:
        if name and name.startswith(LEARNED_PREFIX) and learned_policy(session, name) is None:
            raise InvalidInput(f"unknown policy {name!r}: no trained checkpoint of that name "
                               f"and version")
    if kind == "evaluate" and session.get(SeedList, clean["seed_list"]) is None:
        raise InvalidInput(f"unknown seed list {clean['seed_list']!r}: add it first "
                           f"(POST /api/seed-lists or `flatcell seeds add`)")
    digest = request_hash(kind, clean)
    if idempotency_key is not None:
        if not 1 <= len(idempotency_key) <= 128:
            raise InvalidInput("Idempotency-Key must be 1 to 128 characters")
        existing = session.scalar(select(Job).where(Job.idempotency_key == idempotency_key))
        if existing is not None:
            if existing.request_hash != digest:
                raise InvalidInput("this Idempotency-Key was used for a different job body; "
                                   "use a new key for a new job")
            return existing, False
    job = Job(kind=kind, params=clean, request_hash=digest, idempotency_key=idempotency_key,
              created_by=created_by.id if created_by else None, priority=priority,
              progress_total=total_units(kind, clean), status=JobStatus.queued)
    try:
        with session.begin_nested():
            session.add(job)
            session.flush()
    except IntegrityError:  # a concurrent request with the same key won
        existing = session.scalar(select(Job).where(Job.idempotency_key == idempotency_key))
        if existing is None or existing.request_hash != digest:
            raise
        return existing, False
    return job, True


def get_job(session: Session, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"job {job_id} does not exist")
    return job


def cancel_job(session: Session, job_id: int) -> Job:
    """Queued jobs cancel at once; running ones at their worker's next check (under 1 s)."""
    job = get_job(session, job_id)
    if job.status.finished:
        raise Conflict(f"job {job_id} already {job.status.value}")
    job.cancel_requested = True
    if job.status == JobStatus.queued:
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
               Job.cancel_requested.is_(False))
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


def learned_policy(session: Session, name: str) -> PolicyVersion | None:
    """The registered checkpoint behind learned/NAME@VERSION (options aside), or None."""
    base, _, version = parse_learned(name)[0].removeprefix(LEARNED_PREFIX).partition("@")
    if not version.isdigit():
        return None
    return session.scalar(select(PolicyVersion).where(PolicyVersion.name == base,
                                                      PolicyVersion.version == int(version)))


def register_policy_version(session: Session, *, name: str, version: int, checkpoint: str,
                            config: dict, summary: dict, curves: dict[str, dict[str, list[float]]],
                            job_id: int | None = None) -> PolicyVersion:
    """A learned checkpoint as learned/NAME@VERSION, with its per-epoch training curves."""
    row = PolicyVersion(name=name, version=version, checkpoint=checkpoint, config=config,
                        summary=summary, job_id=job_id)
    session.add(row)
    session.flush()
    for net, curve in curves.items():
        for metric, values in curve.items():
            session.add_all(TrainingMetric(policy_id=row.id, network=net, name=metric,
                                           epoch=i + 1, value=float(v))
                            for i, v in enumerate(values))
    return row
