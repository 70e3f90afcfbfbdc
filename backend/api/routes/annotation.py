"""The labelling loop: next image (leased), submit two points, skip, undo, progress."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy.orm import Session

from backend.api.deps import Labeller, ReadSession, SettingsDep, WriteSession
from backend.api.routes.images import image_public
from backend.api.schemas import (
    AnnotationPublic,
    ImageWithCandidates,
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


def task_for(image: Image) -> Task:
    assert image.lease_token is not None and image.lease_expires_at is not None
    return Task(lease_token=image.lease_token, lease_expires_at=image.lease_expires_at,
                image=image_public(image, ImageWithCandidates))  # type: ignore[arg-type]


def _progress(session: Session, user: Annotator, settings: SettingsDep) -> ProgressPublic:
    p = service.progress(session, user, labels_per_image=settings.labels_per_image)
    return ProgressPublic(**p.__dict__)


@router.post("/next", response_model=NextResponse)
def next_task(
    session: WriteSession, settings: SettingsDep, user: Labeller, body: NextRequest | None = None
) -> NextResponse:
    """Lease the next image to label; `task` is null when nothing is left for you."""
    exclude = tuple((body or NextRequest()).exclude)
    image = service.next_image(session, user, labels_per_image=settings.labels_per_image,
                               lease_seconds=settings.lease_seconds, exclude=exclude)
    return NextResponse(task=task_for(image) if image else None,
                        progress=_progress(session, user, settings))


@router.post("/submit", status_code=201, response_model=AnnotationPublic)
def submit(session: WriteSession, user: Labeller, body: LabelRequest) -> object:
    """Record the left and the right point: both candidates of the leased image, one per side."""
    return service.submit_label(session, user, lease_token=body.lease_token,
                                left_candidate_id=body.left_candidate_id,
                                right_candidate_id=body.right_candidate_id,
                                lead_time_s=body.lead_time_s)


@router.post("/skip", status_code=201, response_model=AnnotationPublic)
def skip(session: WriteSession, user: Labeller, body: SkipRequest) -> object:
    return service.skip(session, user, lease_token=body.lease_token, reason=body.reason,
                        lead_time_s=body.lead_time_s)


@router.post("/undo", response_model=UndoResponse)
def undo(session: WriteSession, settings: SettingsDep, user: Labeller) -> UndoResponse:
    """Undo your last label or skip; its image comes back to you to label again."""
    undone, image = service.undo_last(session, user, lease_seconds=settings.lease_seconds)
    return UndoResponse(undone=AnnotationPublic.model_validate(undone),
                        task=task_for(image) if image else None)


@router.get("/progress", response_model=ProgressPublic)
def progress(session: ReadSession, settings: SettingsDep, user: Labeller) -> ProgressPublic:
    return _progress(session, user, settings)
