"""Jobs over REST: create (202 + Location, Idempotency-Key), follow (SSE), cancel; trials,
steps with their images, workers. Evaluation tables: routes/evaluations.py.

A client key sees (list, get, events, trials, steps) and cancels only the jobs it created;
another client's job, trial or step is a 404 like a missing one. Supervisors and admins see
all (flatcell.jobs.access). Event streams end within seconds of their key's revocation."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic import ValidationError
from sqlalchemy import exists, func, select

from backend.api.deps import (
    KEY_RECHECK_S,
    DatabaseDep,
    JobClient,
    ReadSession,
    SettingsDep,
    StoreDep,
    key_still_live,
)
from backend.api.errors import PNG, errors
from backend.api.params import IdPath, Offset, TextFilter
from backend.api.routes.viewer import is_alive, viewer_path
from backend.api.schemas import (
    JobCreate,
    JobKindPublic,
    JobPublic,
    ListOf,
    StepPublic,
    TrialPublic,
    TrialWithSteps,
    WorkerPublic,
)
from flatcell.config import Settings
from flatcell.db.models import Annotator, Job, JobStatus, Role, Step, Trial, WorkerRow, utcnow
from flatcell.errors import InvalidInput, NotFound
from flatcell.jobs import access, service
from flatcell.jobs.params import INTERNAL_KINDS, KINDS, EvaluateParams, JobParams, validate_params

router = APIRouter(tags=["jobs"])
EVENT_POLL_S = 0.25


def step_public(step: Step) -> StepPublic:
    out = StepPublic.model_validate(step)
    return out.model_copy(update={
        "before_url": f"/api/steps/{step.id}/before.png",
        "after_url": f"/api/steps/{step.id}/after.png" if step.after_sha else None,
        "replay": step.replay_file is not None})


def params_schema(model: type) -> dict:
    """The params' JSON schema with the defaults that come from factories filled in."""
    schema = model.model_json_schema()  # type: ignore[attr-defined]
    for name, field in model.model_fields.items():  # type: ignore[attr-defined]
        prop = schema.get("properties", {}).get(name)
        if prop is not None and "default" not in prop and not field.is_required():
            prop["default"] = field.get_default(call_default_factory=True)
    return schema


def with_quota(model: type[JobParams], schema: dict, settings: Settings) -> dict:
    """The params' schema with the quota this deployment applies as the maximum of the field
    the job's size grows with (`JobParams.quota_field`; what create_job refuses above), so a
    form offers the limit a job can really have."""
    name = model.quota_field
    prop = schema.get("properties", {}).get(name) if name else None
    if prop is None:
        return schema
    images = model.quota == "images"
    limit = settings.max_job_images if images else settings.max_job_trials
    setting = "FLATCELL_MAX_JOB_IMAGES" if images else "FLATCELL_MAX_JOB_TRIALS"
    bounded = [b for b in [prop, *prop.get("anyOf", [])] if "maximum" in b]
    for b in bounded or [prop]:
        b["maximum"] = min(b.get("maximum", limit), limit)
    per_job = (f"policies × fabrics × seeds: at most {limit} trials per job ({setting})"
               if issubclass(model, EvaluateParams) else f"at most {limit} per job ({setting})")
    prop["description"] = "; ".join(x for x in (prop.get("description"), per_job) if x)
    return schema


@router.get("/job-kinds", response_model=ListOf[JobKindPublic])
def job_kinds(_: JobClient, settings: SettingsDep) -> object:
    """Every job kind with the JSON schema of its params (the dashboard's "New job" form is
    generated from these); policy fields carry "format": "policy". A count or trials field's
    maximum is this deployment's per-job quota where that is lower than the params allow.
    Internal kinds (queued by the system, refused from POST /api/jobs) are listed with
    internal: true."""
    data = [JobKindPublic(kind=kind, description=(model.__doc__ or "").strip(),
                          internal=model.internal,
                          params_schema=with_quota(model, params_schema(model), settings))
            for kind, model in sorted({**KINDS, **INTERNAL_KINDS}.items())]
    return ListOf[JobKindPublic](data=data, count=len(data))


def strict_params(kind: str, params: dict) -> None:
    """The params as strictly typed as the body (StrictBody): validated as the JSON they came
    as, in strict mode, so "5", 5.0 and true are not a count, 1 not a flag. A fault the
    service's own (lax) validation finds too is its 422 and message; a loose type alone, the
    same message's form."""
    model = KINDS.get(kind)
    if model is None:
        return  # the service names the kinds there are
    try:
        model.model_validate_json(json.dumps(params), strict=True)
    except ValidationError as exc:
        validate_params(kind, params)  # raises InvalidInput for what it finds itself
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'params'}: "
                             f"{e['msg'].removeprefix('Value error, ')}" for e in exc.errors())
        raise InvalidInput(f"invalid {kind} params: {problems}") from None


@router.post("/jobs", status_code=202, response_model=JobPublic)
def create_job(
    db: DatabaseDep, settings: SettingsDep, user: JobClient, body: JobCreate, response: Response,
    idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key")] = None,
) -> JobPublic:
    """Queue a job. Repeating a request with the same Idempotency-Key returns the same job.
    Flatten, collect and evaluate jobs of more than FLATCELL_SHARD_TRIALS trials are queued as
    shards that several workers run at once; the job reads as one."""
    strict_params(body.kind, body.params)
    with db.session(write=True) as s:
        job, created = service.create_job(s, body.kind, body.params, created_by=user,
                                          idempotency_key=idempotency_key,
                                          priority=body.priority,
                                          shard_trials=settings.shard_trials,
                                          max_images=settings.max_job_images,
                                          max_trials=settings.max_job_trials)
        out = JobPublic.model_validate(job)
    response.headers["Location"] = f"/api/jobs/{out.id}"
    if not created:
        response.headers["Idempotent-Replayed"] = "true"
    return out


@router.get("/jobs", response_model=ListOf[JobPublic])
def list_jobs(session: ReadSession, user: JobClient, status: JobStatus | None = None,
              kind: TextFilter = None,
              has_trials: Annotated[bool | None, Query(
                  description="true: only jobs with at least one trial; false: only without")]
              = None, offset: Offset = 0,
              limit: Annotated[int, Query(ge=1, le=500)] = 50) -> object:
    conds = [c for c in ((Job.status == status) if status else None,
                         # internal jobs (an executed label each) only when asked for by kind
                         (Job.kind == kind) if kind else Job.kind.not_in(INTERNAL_KINDS),
                         Job.parent_id.is_(None)) if c is not None]  # shards: under their job
    if has_trials is not None:  # a sharded job's trials are its own (the shards run them)
        with_trials = exists().where(Trial.job_id == Job.id)
        conds.append(with_trials if has_trials else ~with_trials)
    conds += access.visible_to(user)  # a client: its own jobs
    rows = session.scalars(select(Job).where(*conds).order_by(Job.id.desc())
                           .offset(offset).limit(limit))
    count = session.scalar(select(func.count(Job.id)).where(*conds)) or 0
    return ListOf[JobPublic](data=[JobPublic.model_validate(r) for r in rows], count=count)


@router.get("/jobs/{job_id}", response_model=JobPublic)
def get_job(session: ReadSession, user: JobClient, job_id: IdPath) -> object:
    return JobPublic.model_validate(access.get_job(session, job_id, user))


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobPublic,
             responses=errors(409))
def cancel_job(db: DatabaseDep, user: JobClient, job_id: IdPath) -> JobPublic:
    """Cancel: at once if queued, within a second if running. Clients cancel their own jobs."""
    with db.session(write=True) as s:
        return JobPublic.model_validate(service.cancel_job(s, job_id, user))


def _may_see(session: ReadSession, user: Annotator, job_id: int) -> bool:
    try:
        access.get_job(session, job_id, user)
    except NotFound:
        return False
    return True


def _snapshot(db: DatabaseDep, user: Annotator, job_id: int,
              after_step: int) -> tuple[JobPublic, list[dict]]:
    with db.session() as s:
        job = JobPublic.model_validate(access.get_job(s, job_id, user))
        rows = s.execute(
            select(Step, Trial.index, Trial.id).join(Trial, Step.trial_id == Trial.id)
            .where(Trial.job_id == job_id, Step.id > after_step).order_by(Step.id)
        ).all()
        steps = [{"trial_id": tid, "trial_index": tindex, **step_public(st).model_dump(mode="json"),
                  "step_id": st.id} for st, tindex, tid in rows]
    return job, steps


def _job_visible(db: DatabaseDep, user: JobClient, job_id: IdPath) -> None:
    """A 404 for a missing (or another client's) job, before a stream starts: an error raised
    inside the stream could no longer change its status."""
    with db.session() as s:
        access.get_job(s, job_id, user)


async def _rechecked(request: Request, checked: float) -> float | None:
    """Every KEY_RECHECK_S of a stream: None if its key was revoked meanwhile, else when it
    was last found live."""
    loop = asyncio.get_running_loop()
    if loop.time() - checked < KEY_RECHECK_S:
        return checked
    return loop.time() if await run_in_threadpool(key_still_live, request) else None


@router.get("/jobs/{job_id}/events", response_class=EventSourceResponse)
async def job_events(request: Request, db: DatabaseDep, user: JobClient, job_id: IdPath,
                     _: Annotated[None, Depends(_job_visible)]) -> AsyncIterator[ServerSentEvent]:
    """Server-sent events: `progress` when it changes (a train job's with `latest`: the
    network, epoch and losses of the epoch just finished), `step` for each finished
    operation, then `end` with the final status."""
    last_step, last_progress = 0, None
    checked = asyncio.get_running_loop().time()
    while True:
        if (live := await _rechecked(request, checked)) is None:
            return  # revoked: the stream ends, and a reconnect gets a 401
        checked = live
        job, steps = await run_in_threadpool(_snapshot, db, user, job_id, last_step)
        for st in steps:
            last_step = st["step_id"]
            yield ServerSentEvent(event="step", data=st, id=str(last_step))
        progress = (job.status.value, job.progress_done, job.progress_total)
        if progress != last_progress:
            last_progress = progress
            latest = (job.result or {}).get("latest") if not job.status.finished else None
            yield ServerSentEvent(event="progress", data={
                "status": job.status.value, "done": job.progress_done,
                "total": job.progress_total,
                **({"latest": latest} if latest else {})})  # a train job's epoch losses
        if job.status.finished:
            yield ServerSentEvent(event="end", data=job.model_dump(mode="json"))
            return
        await asyncio.sleep(EVENT_POLL_S)


@router.get("/jobs/{job_id}/trials", response_model=ListOf[TrialPublic])
def job_trials(session: ReadSession, user: JobClient, job_id: IdPath) -> object:
    access.get_job(session, job_id, user)
    rows = list(session.scalars(select(Trial).where(Trial.job_id == job_id).order_by(Trial.index)))
    return ListOf[TrialPublic](data=[TrialPublic.model_validate(r) for r in rows], count=len(rows))


@router.get("/trials/{trial_id}", response_model=TrialWithSteps)
def get_trial(session: ReadSession, user: JobClient, trial_id: IdPath) -> object:
    trial = session.get(Trial, trial_id)
    if trial is None or not _may_see(session, user, trial.job_id):
        raise NotFound(f"trial {trial_id} does not exist")
    base = TrialPublic.model_validate(trial).model_dump()
    return TrialWithSteps(**base, steps=[step_public(s) for s in trial.steps])


@router.get("/steps/{step_id}/{which}.png", response_class=FileResponse, responses=PNG)
def step_image(session: ReadSession, store: StoreDep, user: JobClient, step_id: IdPath,
               which: Literal["before", "after"]) -> FileResponse:
    step = session.get(Step, step_id)
    if step is None or not _may_see(session, user, step.trial.job_id):
        raise NotFound(f"step {step_id} does not exist")
    sha = step.before_sha if which == "before" else step.after_sha
    if sha is None:
        raise NotFound(f"step {step_id} failed and has no after image")
    path = store.step_path(sha)
    if not path.is_file():  # the row outlived its file (deleted by hand, a lost volume)
        raise NotFound(f"step {step_id}'s {which} image is missing from the store")
    return FileResponse(path, media_type="image/png",
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})


@router.get("/workers", response_model=ListOf[WorkerPublic])
def workers(session: ReadSession, user: JobClient) -> object:
    """Running workers: the job each is on and its 3-D viewer (through /viewer/{id}/).

    Scoped like jobs: a client lists only the workers on its own jobs, without their viewer
    (viewer_url, viewer_path: null; viewers are for supervisors and admins) and without a
    replay of a trial that is not its own. Supervisors and admins see every worker."""
    query = select(WorkerRow).order_by(WorkerRow.started_at)
    scope = access.visible_to(user)
    if scope:  # a worker that is on a job, and that job one the user may see
        query = query.where(WorkerRow.job_id.in_(select(Job.id).where(*scope)))
    rows = list(session.scalars(query))
    viewers = user.role in (Role.supervisor, Role.admin)  # who may open a viewer (viewer.py)
    job_ids = {r.job_id for r in rows if r.job_id is not None}
    internal = set(session.scalars(select(Job.id).where(
        Job.id.in_(job_ids), Job.kind.in_(INTERNAL_KINDS)))) if job_ids else set()
    now = utcnow()
    data = []
    for r in rows:
        out = WorkerPublic.model_validate(r).model_copy(update={
            "alive": is_alive(r.heartbeat_at, now), "job_internal": r.job_id in internal,
            "viewer_path": viewer_path(r.id) if r.viewer_url and viewers else None})
        if not viewers:
            out = out.model_copy(update={"viewer_url": None})
        if scope and r.replay_trial_id is not None and not _trial_visible(
                session, user, r.replay_trial_id):
            out = out.model_copy(update={"replay_trial_id": None, "replay_step_index": None})
        data.append(out)
    return ListOf[WorkerPublic](data=data, count=len(data))


def _trial_visible(session: ReadSession, user: Annotator, trial_id: int) -> bool:
    trial = session.get(Trial, trial_id)
    return trial is not None and _may_see(session, user, trial.job_id)


def _recent_jobs(db: DatabaseDep, user: Annotator, limit: int) -> dict[int, JobPublic]:
    with db.session() as s:
        rows = s.scalars(select(Job).where(*access.visible_to(user),
                                           Job.kind.not_in(INTERNAL_KINDS))
                         .order_by(Job.id.desc()).limit(limit))
        return {r.id: JobPublic.model_validate(r) for r in rows}


def _job_state(job: JobPublic) -> tuple:
    return (job.status, job.progress_done, job.progress_total, job.cancel_requested,
            job.worker_id, job.error)


@router.get("/events", response_class=EventSourceResponse)
async def all_events(request: Request, db: DatabaseDep, user: JobClient,
                     limit: Annotated[int, Query(ge=1, le=500)] = 100,
                     ) -> AsyncIterator[ServerSentEvent]:
    """Server-sent events for the dashboard: a `job` event (the job's JSON) for each of the
    latest jobs at connect, then whenever a job appears or its status or progress changes.
    A client's stream carries only its own jobs."""
    last: dict[int, tuple] = {}
    checked = asyncio.get_running_loop().time()
    while True:
        if (live := await _rechecked(request, checked)) is None:
            return  # revoked: the stream ends, and a reconnect gets a 401
        checked = live
        jobs = await run_in_threadpool(_recent_jobs, db, user, limit)
        for job_id in sorted(jobs):
            state = _job_state(jobs[job_id])
            if last.get(job_id) != state:
                last[job_id] = state
                yield ServerSentEvent(event="job", data=jobs[job_id].model_dump(mode="json"),
                                      id=str(job_id))
        await asyncio.sleep(EVENT_POLL_S)
