"""Jobs created from a request: the params validated by their kind's model
(flatcell.jobs.params), checked against the database (flatcell.jobs.validation), the creator's
priority and the job's size held to their limits (flatcell.jobs.access), then queued
(flatcell.jobs.queue) once per Idempotency-Key and creator; and cancelled by whoever may see
them.

The queue's and access's own operations are named here too, so a caller imports one module.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from flatcell.db.models import Annotator, Job
from flatcell.errors import InvalidInput
from flatcell.jobs import access, queue, validation
from flatcell.jobs.access import get_job, sees_all_jobs, visible_to
from flatcell.jobs.params import INTERNAL_KINDS, parse_params
from flatcell.jobs.queue import (
    URGENT_PRIORITY,
    claim,
    count_jobs,
    finish,
    finish_parent,
    finished_trials,
    heartbeat,
    queue_internal,
    request_hash,
    set_progress,
    urgent_waiting,
)
from flatcell.jobs.validation import collect_jobs, executed_steps

__all__ = ["URGENT_PRIORITY", "cancel_job", "claim", "collect_jobs", "count_jobs",
           "create_job", "executed_steps", "finish", "finish_parent", "finished_trials",
           "get_job", "heartbeat", "queue_internal", "request_hash", "sees_all_jobs",
           "set_progress", "urgent_waiting", "visible_to"]


def create_job(session: Session, kind: str, params: dict, *, created_by: Annotator | None,
               idempotency_key: str | None = None, priority: int = 0,
               shard_trials: int = 0, max_images: int | None = None,
               max_trials: int | None = None) -> tuple[Job, bool]:
    """Validate and queue a job. The same Idempotency-Key and body from the same creator give
    the same job back. Priorities above normal need a supervisor or admin (Forbidden); jobs
    bigger than ``max_images`` / ``max_trials`` are refused (InvalidInput naming the limit).

    A flatten, collect or evaluate job of more than ``shard_trials`` trials is queued as
    shards of that many trials (child jobs any worker claims); the parent is never claimed and
    finishes with its last shard (`finish_parent`)."""
    if kind in INTERNAL_KINDS:
        raise InvalidInput(f"{kind} jobs are queued by flatcell itself (a submitted label on a "
                           "simulated image queues one); clients cannot create them")
    typed = parse_params(kind, params)
    access.check_priority(created_by, priority)
    total = validation.checked_size(session, typed)
    clean = typed.model_dump(mode="json")
    owner = created_by.id if created_by else None
    digest = request_hash(kind, clean)
    existing = queue.replayed(session, owner, idempotency_key, digest)
    if existing is not None:
        return existing, False
    access.check_quota(typed, total, max_images=max_images, max_trials=max_trials)
    return queue.enqueue(session, kind, clean, digest=digest, owner=owner,
                         idempotency_key=idempotency_key, priority=priority, total=total,
                         shard_trials=shard_trials if typed.shardable else 0)


def cancel_job(session: Session, job_id: int, user: Annotator | None = None) -> Job:
    """Queued jobs cancel at once; running ones at their worker's next check (under 1 s).
    A client cancels only its own jobs (another's is NotFound)."""
    return queue.cancel(session, get_job(session, job_id, user))
