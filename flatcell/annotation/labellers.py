"""The labellers panel: per demonstrator, how much, how fast, how consistently and how well.

Agreement is measured on images another person (``FLATCELL_LABELS_PER_IMAGE`` > 1) or the
simulation oracle labelled too: the share with exactly the same candidate pair, and the mean
distance of the two points (left to left, right to right) in pixels.
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, aliased

from flatcell.db.models import (
    Annotation,
    AnnotationKind,
    AnnotationSource,
    Annotator,
    Candidate,
    LabelExecution,
)


@dataclass
class Labeller:
    annotator: Annotator
    labels: int = 0
    skips: int = 0
    median_lead_time_s: float | None = None
    shared_images: int = 0
    pair_agreement: float | None = None
    mean_point_distance_px: float | None = None
    oracle_images: int = 0
    oracle_agreement: float | None = None
    oracle_distance_px: float | None = None
    executed: int = 0
    mean_reward: float | None = None
    suggested: int = 0
    accepted: int = 0
    moved: int = 0
    replaced: int = 0
    mean_moved_px: float | None = None


def _mean(xs: list[float], digits: int = 3) -> float | None:
    return round(float(np.mean(xs)), digits) if xs else None


def figures(session: Session) -> list[Labeller]:
    """One row per person with a live human annotation, by name."""
    left, right = aliased(Candidate), aliased(Candidate)
    rows = session.execute(
        select(Annotation.annotator_id, Annotation.image_id, Annotation.kind, Annotation.source,
               Annotation.left_candidate_id, Annotation.right_candidate_id,
               Annotation.lead_time_s, Annotation.suggestion_outcome,
               Annotation.suggestion_moved_px, left.x, left.y, right.x, right.y,
               LabelExecution.status, LabelExecution.reward)
        .outerjoin(left, left.id == Annotation.left_candidate_id)
        .outerjoin(right, right.id == Annotation.right_candidate_id)
        .outerjoin(LabelExecution, LabelExecution.annotation_id == Annotation.id)
        .where(Annotation.undone_at.is_(None))
    ).all()
    # image → [(annotator, pair, points)] of human labels; image → the oracle's
    human: dict[int, list[tuple[int, tuple, np.ndarray]]] = defaultdict(list)
    oracle: dict[int, tuple[tuple, np.ndarray]] = {}
    people: dict[int, dict] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r.kind == AnnotationKind.label:
            pair = (r.left_candidate_id, r.right_candidate_id)
            pts = np.array([[r[9], r[10]], [r[11], r[12]]], dtype=float)
            if r.source == AnnotationSource.oracle:
                oracle[r.image_id] = (pair, pts)
                continue
            human[r.image_id].append((r.annotator_id, pair, pts))
        if r.source != AnnotationSource.human:
            continue
        p = people[r.annotator_id]
        if r.kind == AnnotationKind.skip:
            p["skips"].append(1)
            continue
        p["labels"].append(r.image_id)
        if r.lead_time_s is not None:
            p["lead"].append(r.lead_time_s)
        if r.status == "done" and r.reward is not None:
            p["reward"].append(r.reward)
        if r.suggestion_outcome is not None:
            p[r.suggestion_outcome].append(1)
            p["moved_px"].append(r.suggestion_moved_px or 0.0)
    for image_id, labels in human.items():
        for who, pair, pts in labels:
            p = people[who]
            others = [(pr, pt) for w, pr, pt in labels if w != who]
            if others:
                p["shared"].append(image_id)
                p["same_pair"].append(float(np.mean([pr == pair for pr, _ in others])))
                p["dist"].append(float(np.mean([np.linalg.norm(pt - pts, axis=1).mean()
                                                for _, pt in others])))
            if image_id in oracle:
                opair, opts = oracle[image_id]
                p["oracle_same"].append(float(opair == pair))
                p["oracle_dist"].append(float(np.linalg.norm(opts - pts, axis=1).mean()))
    names = {a.id: a for a in session.scalars(select(Annotator).where(
        Annotator.id.in_(list(people))))}
    out = []
    for who, p in people.items():
        lead = p["lead"]
        out.append(Labeller(
            annotator=names[who], labels=len(p["labels"]), skips=len(p["skips"]),
            median_lead_time_s=round(statistics.median(lead), 3) if lead else None,
            shared_images=len(p["shared"]), pair_agreement=_mean(p["same_pair"]),
            mean_point_distance_px=_mean(p["dist"], 2), oracle_images=len(p["oracle_same"]),
            oracle_agreement=_mean(p["oracle_same"]), oracle_distance_px=_mean(p["oracle_dist"], 2),
            executed=len(p["reward"]), mean_reward=_mean(p["reward"]),
            suggested=len(p["moved_px"]), accepted=len(p["accepted"]), moved=len(p["moved"]),
            replaced=len(p["replaced"]), mean_moved_px=_mean(p["moved_px"], 2)))
    return sorted(out, key=lambda r: r.annotator.name)
