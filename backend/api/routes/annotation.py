"""The labelling loop: next image (leased), submit two points, skip, undo, progress; the
executed result of a label; the labellers' figures."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from sqlalchemy.orm import Session

from backend.api.deps import (
    CandidateCache,
    DatabaseDep,
    Labeller,
    ReadSession,
    SettingsDep,
    StoreDep,
    Supervisor,
)
from backend.api.errors import PNG, errors
from backend.api.params import IdPath
from backend.api.routes.images import with_candidates
from backend.api.schemas import (
    AnnotationPublic,
    AnnotatorPublic,
    ExecutionPublic,
    LabellerPublic,
    LabelRequest,
    ListOf,
    NextRequest,
    NextResponse,
    ProgressPublic,
    SkipRequest,
    Task,
    UndoResponse,
)
from backend.api.suggest import ImageRef, Suggester
from flatcell.annotation import labellers as labeller_stats, service
from flatcell.config import Settings
from flatcell.db.models import Annotator, Image, LabelExecution
from flatcell.db.session import Database
from flatcell.errors import NotFound

router = APIRouter(prefix="/annotation", tags=["annotation"])


def task_for(session: Session, image: Image, cache: CandidateCache) -> Task:
    assert image.lease_token is not None and image.lease_expires_at is not None
    return Task(lease_token=image.lease_token, lease_expires_at=image.lease_expires_at,
                image=with_candidates(session, image, cache))


def _answer(db: Database, user: Annotator, settings: Settings, cache: CandidateCache,
            image: Image | None) -> tuple[Task | None, ProgressPublic]:
    """The task of a leased image and the labeller's progress: reads, after the write
    transaction that leased it (its row stays loaded), so the write lock is held for the
    lease alone."""
    with db.session() as session:
        task = task_for(session, image, cache) if image else None
        return task, _progress(session, user, settings)


def _suggester(request: Request) -> Suggester | None:
    return getattr(request.app.state, "suggester", None)


def _ref(image: Image | None) -> ImageRef | None:
    if image is None:
        return None
    textured = image.appearance is not None and image.outline  # its mask came from a model
    return ImageRef(image.id, image.sha256, image.full_area_px,
                    outline=image.outline if textured else None)


def _with_suggestion(request: Request, task: Task | None, image: ImageRef | None) -> None:
    """The suggester's pair, computed after the write transaction (it may take 50 ms)."""
    suggester = _suggester(request)
    if task is None or image is None or suggester is None or not suggester.enabled:
        return
    task.suggestion = suggester.suggest(image, task.image.candidates)


def _progress(session: Session, user: Annotator, settings: SettingsDep) -> ProgressPublic:
    p = service.progress(session, user, labels_per_image=settings.labels_per_image)
    return ProgressPublic(**p.__dict__)


# The labelling loop's routes are async and run their database work (and a suggestion) in
# one thread-pool call: a plain-def route takes a second hop for FastAPI's check of its
# answer, which on the event loop is a look at a model it already is.


@router.post("/next", response_model=NextResponse)
async def next_task(
    request: Request, db: DatabaseDep, settings: SettingsDep, cache: CandidateCache,
    user: Labeller, body: NextRequest | None = None,
) -> NextResponse:
    """Lease the next image to label; `task` is null when nothing is left for you. With a
    suggester set, the task carries its pair."""
    return await run_in_threadpool(_next, request, db, settings, cache, user, body)


def _next(request: Request, db: Database, settings: Settings, cache: CandidateCache,
          user: Annotator, body: NextRequest | None) -> NextResponse:
    exclude = tuple((body or NextRequest()).exclude)
    with db.session(write=True) as session:
        image = service.next_image(session, user, labels_per_image=settings.labels_per_image,
                                   lease_seconds=settings.lease_seconds, exclude=exclude)
    task, progress = _answer(db, user, settings, cache, image)
    response = NextResponse(task=task, progress=progress)
    _with_suggestion(request, response.task, _ref(image))
    return response


def _public(annotation: object) -> AnnotationPublic:
    out = AnnotationPublic.model_validate(annotation)
    if getattr(annotation, "execution", None) is not None:
        out.execution_url = f"/api/annotation/executions/{out.id}"
    return out


@router.post("/submit", status_code=201, response_model=AnnotationPublic,
             responses=errors(409))
async def submit(db: DatabaseDep, settings: SettingsDep, user: Labeller,
                 body: LabelRequest) -> AnnotationPublic:
    """Record the left and the right point: both candidates of the leased image, one per side.
    A label on a simulated image is then executed on the simulated cell (`execution_url`)."""
    return await run_in_threadpool(_submit, db, settings, user, body)


def _submit(db: Database, settings: Settings, user: Annotator,
            body: LabelRequest) -> AnnotationPublic:
    suggested = None if body.suggestion is None else service.Suggested(
        policy=body.suggestion.policy, left_candidate_id=body.suggestion.left_candidate_id,
        right_candidate_id=body.suggestion.right_candidate_id)
    with db.session(write=True) as session:
        annotation = service.submit_label(
            session, user, lease_token=body.lease_token,
            left_candidate_id=body.left_candidate_id,
            right_candidate_id=body.right_candidate_id, lead_time_s=body.lead_time_s,
            suggestion=suggested, spacing_px=settings.candidate_spacing_px)
    return _public(annotation)  # committed: the row, its points and its execution are loaded


@router.post("/skip", status_code=201, response_model=AnnotationPublic,
             responses=errors(409))
async def skip(db: DatabaseDep, user: Labeller, body: SkipRequest) -> AnnotationPublic:
    def work() -> AnnotationPublic:
        with db.session(write=True) as session:
            return AnnotationPublic.model_validate(service.skip(
                session, user, lease_token=body.lease_token, reason=body.reason,
                lead_time_s=body.lead_time_s))

    return await run_in_threadpool(work)


@router.post("/undo", response_model=UndoResponse, responses=errors(409))
async def undo(request: Request, db: DatabaseDep, settings: SettingsDep, cache: CandidateCache,
               user: Labeller) -> UndoResponse:
    """Undo your last label or skip; its image comes back to you to label again."""
    return await run_in_threadpool(_undo, request, db, settings, cache, user)


def _undo(request: Request, db: Database, settings: Settings, cache: CandidateCache,
          user: Annotator) -> UndoResponse:
    with db.session(write=True) as session:
        undone, image = service.undo_last(session, user, lease_seconds=settings.lease_seconds)
        undone_public = AnnotationPublic.model_validate(undone)
    task, progress = _answer(db, user, settings, cache, image)
    response = UndoResponse(undone=undone_public, task=task, progress=progress)
    _with_suggestion(request, response.task, _ref(image))
    return response


@router.get("/progress", response_model=ProgressPublic)
def progress(session: ReadSession, settings: SettingsDep, user: Labeller) -> ProgressPublic:
    return _progress(session, user, settings)


def execution_public(row: LabelExecution, image_id: int) -> ExecutionPublic:
    base = f"/api/annotation/executions/{row.annotation_id}"
    return ExecutionPublic(
        annotation_id=row.annotation_id, image_id=image_id, status=row.status,
        coverage_before=row.coverage_before, coverage_after=row.coverage_after,
        reward=row.reward, stop_reason=row.stop_reason, error=row.error,
        created_at=row.created_at, finished_at=row.finished_at,
        before_url=f"{base}/before.png" if row.before_sha else None,
        after_url=f"{base}/after.png" if row.after_sha else None)


@router.get("/executions/{annotation_id}", response_model=ExecutionPublic)
def execution(session: ReadSession, user: Labeller, annotation_id: IdPath) -> ExecutionPublic:
    """A label's execution on the simulated cell: queued, running, then done with the before
    and after images, coverage and reward (or failed, with the reason). Your own labels only
    (supervisors and admins: any)."""
    row = service.execution_of(session, user, annotation_id)
    return execution_public(row, row.annotation.image_id)


@router.get("/executions/{annotation_id}/{which}.png", response_class=FileResponse,
            responses=PNG)
def execution_image(session: ReadSession, store: StoreDep, user: Labeller,
                    annotation_id: IdPath, which: Literal["before", "after"]) -> FileResponse:
    row = service.execution_of(session, user, annotation_id)
    sha = row.before_sha if which == "before" else row.after_sha
    if sha is None:
        raise NotFound(f"the execution of annotation {annotation_id} has no {which} image "
                       f"({row.status})")
    path = store.step_path(sha)
    if not path.is_file():
        raise NotFound(f"the {which} image of annotation {annotation_id} is missing from the "
                       "store")
    return FileResponse(path, media_type="image/png",
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})


@router.get("/labellers", response_model=ListOf[LabellerPublic])
def labellers(session: ReadSession, settings: SettingsDep, _: Supervisor) -> object:
    """Per demonstrator: labels, median seconds per label, agreement with other labellers on
    the same image and with the simulation oracle, the mean reward of their executed labels,
    and what they did with suggestions."""
    rows = labeller_stats.figures(session)
    data = [LabellerPublic(annotator=AnnotatorPublic.model_validate(r.annotator),
                           **{k: v for k, v in r.__dict__.items() if k != "annotator"})
            for r in rows]
    return ListOf[LabellerPublic](data=data, count=len(data))
