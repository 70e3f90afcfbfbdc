"""The labelling loop: next image (leased), submit two points, skip, undo, progress."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy.orm import Session

from backend.api.deps import CandidateCache, DatabaseDep, Labeller, ReadSession, SettingsDep
from backend.api.errors import errors
from backend.api.routes.images import with_candidates
from backend.api.schemas import (
    AnnotationPublic,
    LabelRequest,
    NextRequest,
    NextResponse,
    ProgressPublic,
    SkipRequest,
    Task,
    UndoResponse,
)
from flatcell.annotation import service
from flatcell.db.models import Annotator, Image

router = APIRouter(prefix="/annotation", tags=["annotation"])


def task_for(image: Image, cache: CandidateCache) -> Task:
    assert image.lease_token is not None and image.lease_expires_at is not None
    return Task(lease_token=image.lease_token, lease_expires_at=image.lease_expires_at,
                image=with_candidates(image, cache))


def _progress(session: Session, user: Annotator, settings: SettingsDep) -> ProgressPublic:
    p = service.progress(session, user, labels_per_image=settings.labels_per_image)
    return ProgressPublic(**p.__dict__)


@router.post("/next", response_model=NextResponse)
def next_task(
    db: DatabaseDep, settings: SettingsDep, cache: CandidateCache, user: Labeller,
    body: NextRequest | None = None,
) -> NextResponse:
    """Lease the next image to label; `task` is null when nothing is left for you."""
    exclude = tuple((body or NextRequest()).exclude)
    with db.session(write=True) as session:
        image = service.next_image(session, user, labels_per_image=settings.labels_per_image,
                                   lease_seconds=settings.lease_seconds, exclude=exclude)
        return NextResponse(task=task_for(image, cache) if image else None,
                            progress=_progress(session, user, settings))


@router.post("/submit", status_code=201, response_model=AnnotationPublic,
             responses=errors(409))
def submit(db: DatabaseDep, user: Labeller, body: LabelRequest) -> AnnotationPublic:
    """Record the left and the right point: both candidates of the leased image, one per side."""
    with db.session(write=True) as session:
        return AnnotationPublic.model_validate(service.submit_label(
            session, user, lease_token=body.lease_token,
            left_candidate_id=body.left_candidate_id,
            right_candidate_id=body.right_candidate_id, lead_time_s=body.lead_time_s))


@router.post("/skip", status_code=201, response_model=AnnotationPublic,
             responses=errors(409))
def skip(db: DatabaseDep, user: Labeller, body: SkipRequest) -> AnnotationPublic:
    with db.session(write=True) as session:
        return AnnotationPublic.model_validate(service.skip(
            session, user, lease_token=body.lease_token, reason=body.reason,
            lead_time_s=body.lead_time_s))


@router.post("/undo", response_model=UndoResponse, responses=errors(409))
def undo(db: DatabaseDep, settings: SettingsDep, cache: CandidateCache,
         user: Labeller) -> UndoResponse:
    """Undo your last label or skip; its image comes back to you to label again."""
    with db.session(write=True) as session:
        undone, image = service.undo_last(session, user, lease_seconds=settings.lease_seconds)
        return UndoResponse(undone=AnnotationPublic.model_validate(undone),
                            task=task_for(image, cache) if image else None)


@router.get("/progress", response_model=ProgressPublic)
def progress(session: ReadSession, settings: SettingsDep, user: Labeller) -> ProgressPublic:
    return _progress(session, user, settings)
