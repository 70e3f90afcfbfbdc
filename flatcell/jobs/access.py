"""Who may see, cancel and prioritise which job, and how big a job may be.

Jobs belong to the annotator whose key created them (``created_by``). A client sees and cancels
only its own jobs: another client's job reads as "does not exist" (404, the same as a missing
one, so job ids reveal nothing). Supervisors, admins and the operator's CLI (no user) see and
cancel every job; only they may queue above normal priority (0). A job posted to the API may
not be bigger than the quota its kind counts against (`JobParams.quota`); the CLI has none.
"""

from __future__ import annotations

from sqlalchemy import ColumnElement
from sqlalchemy.orm import Session

from flatcell.db.models import Annotator, Job, Role
from flatcell.errors import Forbidden, InvalidInput, NotFound
from flatcell.jobs.params import EvaluateParams, JobParams

SEES_ALL_JOBS = (Role.supervisor, Role.admin)
NORMAL_PRIORITY = 0


def sees_all_jobs(user: Annotator | None) -> bool:
    """Supervisors, admins and the operator (no user: the CLI, the worker) see every job."""
    return user is None or user.role in SEES_ALL_JOBS


def visible_to(user: Annotator | None) -> list[ColumnElement[bool]]:
    """WHERE clauses that keep a query on Job to the jobs `user` may see."""
    if sees_all_jobs(user):
        return []
    assert user is not None
    return [Job.created_by == user.id]


def get_job(session: Session, job_id: int, user: Annotator | None = None) -> Job:
    """The job, if `user` may see it (None: the operator, who sees all); else NotFound."""
    job = session.get(Job, job_id)
    if job is None or not (sees_all_jobs(user) or (user and job.created_by == user.id)):
        raise NotFound(f"job {job_id} does not exist")
    return job


def check_priority(user: Annotator | None, priority: int) -> None:
    """Forbidden (403, naming the key's role) for a priority above normal from a client."""
    if priority > NORMAL_PRIORITY and not sees_all_jobs(user):
        assert user is not None
        raise Forbidden(f"priority {priority} is above normal ({NORMAL_PRIORITY}) and needs a "
                        f"supervisor or admin key; yours is a {user.role.value} key")


def check_quota(params: JobParams, total: int, *, max_images: int | None,
                max_trials: int | None) -> None:
    """InvalidInput (422) naming the limit when a job asks for more than one job may."""
    if params.quota == "images":
        if max_images is not None and total > max_images:
            raise InvalidInput(
                f"count {total} is over the limit of {max_images} images per job "
                f"(FLATCELL_MAX_JOB_IMAGES): queue several jobs of at most {max_images}, "
                "or ask the operator to raise the limit")
    elif params.quota == "trials" and max_trials is not None and total > max_trials:
        if isinstance(params, EvaluateParams):
            groups = len(params.policies) * len(params.fabrics)
            asked = (f"{len(params.policies)} policies × {len(params.fabrics)} fabrics × "
                     f"{total // groups} seeds = {total} trials")
        else:
            asked = f"trials {total}"
        raise InvalidInput(
            f"{asked} is over the limit of {max_trials} trials per job "
            f"(FLATCELL_MAX_JOB_TRIALS): queue several smaller jobs, or ask the operator to "
            "raise the limit")
