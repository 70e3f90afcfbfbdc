"""The labelling workflow over the database; the API and the CLI both call these."""

from __future__ import annotations

import datetime as dt
import secrets
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from sqlalchemy import CursorResult, and_, func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from flatcell.db.models import (
    Annotation,
    AnnotationKind,
    AnnotationSource,
    Annotator,
    Candidate,
    Image,
    Job,
    JobStatus,
    LabelExecution,
    Review,
    Role,
    Side,
    utcnow,
)
from flatcell.errors import Conflict, InvalidInput, NotFound
from flatcell.jobs.service import queue_internal

EXECUTE_KIND = "execute-label"
MOVED_WITHIN_SPACINGS = 1.5  # a changed point this close to the suggested one was "moved"


@dataclass(frozen=True)
class Suggested:
    """The pair a policy suggested for an image, as the page showed it."""

    policy: str
    left_candidate_id: int
    right_candidate_id: int


def _open_for(annotator: Annotator, labels_per_image: int):  # type: ignore[no-untyped-def]
    """Images this annotator could still label: short of k human labels, not yet seen by them."""
    mine = select(Annotation.image_id).where(
        Annotation.annotator_id == annotator.id, Annotation.undone_at.is_(None)
    )
    return and_(Image.human_labels < labels_per_image, Image.id.not_in(mine))


def _lease_free_or_mine(annotator: Annotator, now: dt.datetime):  # type: ignore[no-untyped-def]
    return or_(
        Image.lease_expires_at.is_(None),
        Image.lease_expires_at <= now,
        Image.leased_by == annotator.id,
    )


def next_image(
    session: Session,
    annotator: Annotator,
    *,
    labels_per_image: int,
    lease_seconds: int,
    exclude: tuple[int, ...] = (),
) -> Image | None:
    """Lease the next image to this annotator (renewing one they already hold), or None.

    ``exclude`` lets the page prefetch: it asks for the next image while showing one.
    """
    now = utcnow()
    expires = now + dt.timedelta(seconds=lease_seconds)
    held = session.scalar(
        select(Image)
        .where(Image.leased_by == annotator.id, Image.lease_expires_at > now,
               Image.id.not_in(exclude), _open_for(annotator, labels_per_image))
        .order_by(Image.lease_started_at, Image.id)
        .limit(1)
    )
    if held is not None:
        held.lease_expires_at = expires
        return held
    for _ in range(8):
        image_id = session.scalar(
            select(Image.id)
            .where(_lease_free_or_mine(annotator, now), Image.id.not_in(exclude),
                   _open_for(annotator, labels_per_image))
            .order_by(Image.id)
            .limit(1)
        )
        if image_id is None:
            return None
        # Conditional update: on PostgreSQL two annotators may pick the same row; one wins.
        claimed = cast("CursorResult[Any]", session.execute(
            update(Image)
            .where(Image.id == image_id, _lease_free_or_mine(annotator, now))
            .values(lease_token=secrets.token_hex(16), leased_by=annotator.id,
                    lease_started_at=now, lease_expires_at=expires)
            .execution_options(synchronize_session=False)
        ))
        if claimed.rowcount == 1:
            image = session.get(Image, image_id, populate_existing=True)
            assert image is not None
            return image
    return None


def _leased_image(session: Session, annotator: Annotator, lease_token: str) -> Image:
    image = session.scalar(select(Image).where(Image.lease_token == lease_token))
    if image is None:
        raise Conflict("this lease is no longer valid (already used, undone or replaced); "
                       "fetch the next image")
    if image.leased_by != annotator.id:
        raise Conflict(f"image {image.id} is leased to another annotator; fetch the next image")
    if image.lease_expires_at is None or image.lease_expires_at <= utcnow():
        raise Conflict(f"your lease on image {image.id} expired at "
                       f"{image.lease_expires_at:%H:%M:%S} UTC; fetch the next image")
    return image


def _release(image: Image) -> None:
    image.lease_token = None
    image.leased_by = None
    image.lease_started_at = None
    image.lease_expires_at = None


def _lead_time(image: Image, reported: float | None) -> float | None:
    if reported is not None:
        return reported
    if image.lease_started_at is None:
        return None
    return (utcnow() - image.lease_started_at).total_seconds()


def _count_label(session: Session, image_id: int, delta: int) -> None:
    session.execute(update(Image).where(Image.id == image_id)
                    .values(human_labels=Image.human_labels + delta)
                    .execution_options(synchronize_session=False))


def _record(session: Session, annotation: Annotation, image: Image) -> Annotation:
    session.add(annotation)
    _release(image)
    if annotation.kind == AnnotationKind.label and annotation.source == AnnotationSource.human:
        # Counted in the lease's release, one UPDATE: human_labels = human_labels + 1 in SQL
        # (the attribute reloads if read again), as _count_label does on its own.
        image.human_labels = Image.human_labels + 1
    try:
        with session.begin_nested():
            session.flush()
    except IntegrityError:
        raise Conflict(f"you have already annotated image {image.id}; undo it first") from None
    return annotation


def submit_label(
    session: Session,
    annotator: Annotator,
    *,
    lease_token: str,
    left_candidate_id: int,
    right_candidate_id: int,
    lead_time_s: float | None = None,
    suggestion: Suggested | None = None,
    spacing_px: float = 12.0,
) -> Annotation:
    """Record a two-point label; both points must be this image's candidates, one per side.

    With ``suggestion`` (the pair a policy pre-annotated) the label records the policy and
    whether the demonstrator accepted, moved or replaced it. A label on a simulated image
    queues its execution on the simulated cell (an urgent execute-label job)."""
    image = _leased_image(session, annotator, lease_token)
    pairs = [("", left_candidate_id, right_candidate_id)]
    if suggestion is not None:
        pairs.append(("suggested ", suggestion.left_candidate_id, suggestion.right_candidate_id))
    ids = [cid for _, a, b in pairs for cid in (a, b)]
    rows = {c.id: c for c in session.scalars(select(Candidate).where(Candidate.id.in_(ids)))}
    for what, left_id, right_id in pairs:
        for want, cid in ((Side.left, left_id), (Side.right, right_id)):
            cand = rows.get(cid)
            if cand is None or cand.image_id != image.id:
                raise InvalidInput(f"{what}candidate {cid} is not a candidate of image "
                                   f"{image.id}")
            if cand.side != want:
                raise InvalidInput(
                    f"the {what}{want.value} point must be a {want.value} candidate; "
                    f"candidate {cid} is on the {cand.side.value} side"
                )
    # Its points (and, below, its execution) set as loaded: the answer reads them after the
    # commit without a query.
    annotation = Annotation(
        image_id=image.id, annotator_id=annotator.id, kind=AnnotationKind.label,
        source=AnnotationSource.human, left_candidate_id=left_candidate_id,
        right_candidate_id=right_candidate_id, lead_time_s=_lead_time(image, lead_time_s),
        left=rows[left_candidate_id], right=rows[right_candidate_id], execution=None,
    )
    if suggestion is not None:
        outcome, moved = suggestion_outcome(
            (rows[suggestion.left_candidate_id], rows[suggestion.right_candidate_id]),
            (rows[left_candidate_id], rows[right_candidate_id]), spacing_px)
        annotation.suggested_by = suggestion.policy
        annotation.suggested_left_id = suggestion.left_candidate_id
        annotation.suggested_right_id = suggestion.right_candidate_id
        annotation.suggestion_outcome = outcome
        annotation.suggestion_moved_px = moved
    sim_start = image.sim_seed is not None
    _record(session, annotation, image)
    if sim_start:
        queue_execution(session, annotation)
    return annotation


def suggestion_outcome(suggested: tuple[Candidate, Candidate], chosen: tuple[Candidate, Candidate],
                       spacing_px: float) -> tuple[str, float]:
    """accepted (the same pair), moved (each changed point within 1.5 spacings of the
    suggested one) or replaced; and the mean distance of the two points from it (px)."""
    d = [float(np.hypot(s.x - c.x, s.y - c.y)) for s, c in zip(suggested, chosen, strict=True)]
    moved = round(sum(d) / 2, 3)
    if max(d) == 0:
        return "accepted", 0.0
    if max(d) <= MOVED_WITHIN_SPACINGS * spacing_px:
        return "moved", moved
    return "replaced", moved


def queue_execution(session: Session, annotation: Annotation) -> LabelExecution:
    """The label's execution row and its urgent execute-label job, in the label's transaction."""
    job = queue_internal(session, EXECUTE_KIND, {"annotation_id": annotation.id},
                         created_by=annotation.annotator_id)
    row = LabelExecution(annotation=annotation, job_id=job.id, status="queued")
    session.add(row)
    session.flush()
    return row


def _cancel_execution(session: Session, annotation_id: int, now: dt.datetime) -> None:
    """An undone label's execution that no worker has started is not run (one that has, ends
    and stays for the record)."""
    row = session.scalar(select(LabelExecution).where(
        LabelExecution.annotation_id == annotation_id, LabelExecution.status == "queued"))
    if row is None:
        return
    job = session.get(Job, row.job_id) if row.job_id is not None else None
    if job is not None and job.status == JobStatus.queued:
        job.status, job.cancel_requested, job.finished_at = JobStatus.cancelled, True, now
        row.status, row.finished_at = "cancelled", now


def execution_of(session: Session, user: Annotator, annotation_id: int) -> LabelExecution:
    """The execution of a label: a demonstrator sees only their own labels' (another's reads
    as missing); supervisors and admins see all."""
    row = session.scalar(select(LabelExecution).where(
        LabelExecution.annotation_id == annotation_id))
    annotation = session.get(Annotation, annotation_id)
    if annotation is None or (user.role == Role.demonstrator
                              and annotation.annotator_id != user.id):
        raise NotFound(f"annotation {annotation_id} does not exist")
    if row is None:
        raise NotFound(f"annotation {annotation_id} was not executed: only labels on simulated "
                       "images (with a stored start) are")
    return row


def skip(
    session: Session,
    annotator: Annotator,
    *,
    lease_token: str,
    reason: str,
    lead_time_s: float | None = None,
) -> Annotation:
    reason = reason.strip()
    if not reason:
        raise InvalidInput("a skip needs a reason (for example 'folded over' or 'blurred')")
    image = _leased_image(session, annotator, lease_token)
    return _record(session, Annotation(
        image_id=image.id, annotator_id=annotator.id, kind=AnnotationKind.skip,
        source=AnnotationSource.human, skip_reason=reason[:500],
        lead_time_s=_lead_time(image, lead_time_s),
    ), image)


def undo_last(
    session: Session, annotator: Annotator, *, lease_seconds: int
) -> tuple[Annotation, Image | None]:
    """Mark the annotator's last live annotation undone and lease its image back to them.

    Returns the undone annotation and the re-leased image (None if someone else holds it).
    """
    last = session.scalar(
        select(Annotation)
        .where(Annotation.annotator_id == annotator.id, Annotation.undone_at.is_(None),
               Annotation.source == AnnotationSource.human)
        .order_by(Annotation.id.desc())
        .limit(1)
    )
    if last is None:
        raise Conflict("nothing to undo: you have no live annotation")
    now = utcnow()
    last.undone_at = now
    if last.kind == AnnotationKind.label:
        _count_label(session, last.image_id, -1)
        _cancel_execution(session, last.id, now)
    image = session.get(Image, last.image_id, populate_existing=True)
    assert image is not None
    if image.lease_expires_at is not None and image.lease_expires_at > now \
            and image.leased_by != annotator.id:
        return last, None
    image.lease_token = secrets.token_hex(16)
    image.leased_by = annotator.id
    image.lease_started_at = now
    image.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
    session.flush()
    return last, image


@dataclass(frozen=True)
class Progress:
    labelled: int
    skipped: int
    remaining: int
    total_images: int


def progress(session: Session, annotator: Annotator, *, labels_per_image: int) -> Progress:
    """The annotator's live labels and skips, the images still open to them, all images: one
    statement (every next, undo and progress call asks)."""
    def live(kind: AnnotationKind):  # type: ignore[no-untyped-def]
        return (select(func.count(Annotation.id))
                .where(Annotation.annotator_id == annotator.id, Annotation.undone_at.is_(None),
                       Annotation.kind == kind).scalar_subquery())

    labelled, skipped, remaining, total = session.execute(select(
        live(AnnotationKind.label), live(AnnotationKind.skip),
        select(func.count(Image.id)).where(_open_for(annotator, labels_per_image))
        .scalar_subquery(),
        select(func.count(Image.id)).scalar_subquery(),
    )).one()
    return Progress(labelled=int(labelled or 0), skipped=int(skipped or 0),
                    remaining=int(remaining or 0), total_images=int(total or 0))


def review(
    session: Session, reviewer: Annotator, annotation_id: int, verdict: Review, note: str | None
) -> Annotation:
    annotation = session.get(Annotation, annotation_id)
    if annotation is None:
        raise NotFound(f"annotation {annotation_id} does not exist")
    if annotation.kind != AnnotationKind.label:
        raise InvalidInput(f"annotation {annotation_id} is a skip; only labels are reviewed")
    annotation.review = verdict
    annotation.review_note = note
    annotation.reviewed_by = reviewer.id
    return annotation


ORACLE_NAME = "sim-oracle"


def record_oracle_label(session: Session, image: Image, left_px: tuple[float, float],
                        right_px: tuple[float, float]) -> Annotation | None:
    """A simulation-oracle demonstration: marked source=oracle, never counted as human."""
    oracle = session.scalar(select(Annotator).where(Annotator.name == ORACLE_NAME))
    if oracle is None:
        oracle = Annotator(name=ORACLE_NAME, role=Role.client)
        session.add(oracle)
        session.flush()
    existing = session.scalar(select(Annotation).where(
        Annotation.image_id == image.id, Annotation.annotator_id == oracle.id,
        Annotation.undone_at.is_(None)))
    if existing is not None:
        return existing
    by_xy = {(c.x, c.y): c for c in image.candidates}
    left = by_xy.get((int(round(left_px[0])), int(round(left_px[1]))))
    right = by_xy.get((int(round(right_px[0])), int(round(right_px[1]))))
    if left is None or right is None or left.side != Side.left or right.side != Side.right:
        return None  # the oracle chose from the same grid; a mismatch means other settings
    annotation = Annotation(image_id=image.id, annotator_id=oracle.id, kind=AnnotationKind.label,
                            source=AnnotationSource.oracle, left_candidate_id=left.id,
                            right_candidate_id=right.id, review=Review.pending)
    session.add(annotation)
    session.flush()
    return annotation
