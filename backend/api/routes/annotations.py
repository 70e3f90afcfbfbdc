"""Review: list annotations with filters; supervisors accept or reject labels."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import case, func, select
from sqlalchemy.orm import selectinload

from backend.api.deps import DatabaseDep, Labeller, ReadSession, Supervisor
from backend.api.params import IdFilter, IdPath, Offset
from backend.api.schemas import (
    AnnotationPublic,
    AnnotatorPublic,
    ListOf,
    ReviewerAnnotator,
    ReviewRequest,
)
from flatcell.annotation import service
from flatcell.db.models import (
    Annotation,
    AnnotationKind,
    AnnotationSource,
    Annotator,
    Review,
    Role,
)

router = APIRouter(prefix="/annotations", tags=["annotations"])


@router.get("", response_model=ListOf[AnnotationPublic])
def list_annotations(
    session: ReadSession,
    user: Labeller,
    annotator_id: IdFilter = None,
    image_id: IdFilter = None,
    kind: AnnotationKind | None = None,
    source: AnnotationSource | None = None,
    review: Review | None = None,
    include_undone: bool = False,
    offset: Offset = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> object:
    """Demonstrators see their own annotations; supervisors and admins see everyone's."""
    if user.role == Role.demonstrator:
        annotator_id = user.id
    conds = []
    for col, val in ((Annotation.annotator_id, annotator_id), (Annotation.image_id, image_id),
                     (Annotation.kind, kind), (Annotation.source, source),
                     (Annotation.review, review)):
        if val is not None:
            conds.append(col == val)
    if not include_undone:
        conds.append(Annotation.undone_at.is_(None))
    rows = session.scalars(
        select(Annotation).options(selectinload(Annotation.left), selectinload(Annotation.right))
        .where(*conds).order_by(Annotation.id).offset(offset).limit(limit)
    )
    count = session.scalar(select(func.count(Annotation.id)).where(*conds)) or 0
    return ListOf[AnnotationPublic](data=[AnnotationPublic.model_validate(r) for r in rows],
                                    count=count)


@router.get("/annotators", response_model=ListOf[ReviewerAnnotator])
def annotators_with_labels(session: ReadSession, _: Supervisor) -> object:
    """Everyone with live labels (the review page's annotator filter), by name, with how many
    of their labels are not yet reviewed."""
    pending = func.sum(case((Annotation.review == Review.pending, 1), else_=0))
    rows = session.execute(
        select(Annotator, func.count(Annotation.id), pending)
        .join(Annotation, Annotation.annotator_id == Annotator.id)
        .where(Annotation.kind == AnnotationKind.label, Annotation.undone_at.is_(None))
        .group_by(Annotator.id).order_by(Annotator.name)).all()
    data = [ReviewerAnnotator(annotator=AnnotatorPublic.model_validate(a), labels=n,
                              pending=int(p or 0)) for a, n, p in rows]
    return ListOf[ReviewerAnnotator](data=data, count=len(data))


@router.post("/{annotation_id}/review", response_model=AnnotationPublic)
def review_annotation(
    db: DatabaseDep, user: Supervisor, annotation_id: IdPath, body: ReviewRequest
) -> AnnotationPublic:
    """Accept or reject a label; rejected labels stay out of every export."""
    with db.session(write=True) as session:
        return AnnotationPublic.model_validate(
            service.review(session, user, annotation_id, body.verdict, body.note))
