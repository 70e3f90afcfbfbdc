"""Export labels in the form the networks train on (NPZ per label) and as COCO keypoints."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import or_, select
from sqlalchemy.orm import Session, joinedload

from flatcell.config import Settings
from flatcell.db.models import (
    Annotation,
    AnnotationKind,
    AnnotationSource,
    LabelExecution,
    Review,
)
from flatcell.images import read_png
from flatcell.storage import Store
from flatcell.vision.maps import candidate_map, grasp_map
from flatcell.vision.segment import segment


@dataclass(frozen=True)
class Sample:
    annotation: Annotation
    seg: np.ndarray  # I_seg, H×W×3 uint8
    mask: np.ndarray  # H×W uint8 {0,1}
    candidates: np.ndarray  # I_candidates, H×W uint8 {0,1}
    grasp: np.ndarray  # I_grasp, H×W uint8 {0,1}
    left: tuple[int, int]
    right: tuple[int, int]


def exportable(session: Session, *, sources: tuple[AnnotationSource, ...],
               min_human_reward: float | None = None) -> list[Annotation]:
    """Live labels, not rejected in review, from the given sources, oldest first. With
    ``min_human_reward``, human labels whose execution on the simulated cell measured a lower
    reward are left out (labels never executed stay)."""
    query = (
        select(Annotation)
        .options(joinedload(Annotation.image), joinedload(Annotation.left),
                 joinedload(Annotation.right), joinedload(Annotation.annotator),
                 joinedload(Annotation.execution))
        .where(Annotation.kind == AnnotationKind.label, Annotation.undone_at.is_(None),
               Annotation.review != Review.rejected, Annotation.source.in_(sources))
        .order_by(Annotation.id)
    )
    if min_human_reward is not None:
        query = query.outerjoin(LabelExecution, LabelExecution.annotation_id == Annotation.id) \
            .where(or_(Annotation.source != AnnotationSource.human,
                       LabelExecution.reward.is_(None),
                       LabelExecution.reward >= min_human_reward))
    return list(session.scalars(query).unique())


def samples(annotations: list[Annotation], store: Store, settings: Settings) -> Iterator[Sample]:
    for ann in annotations:
        image = ann.image
        rgb = read_png(store.image_path(image.sha256))
        seg = segment(rgb, min_fraction=settings.min_fabric_fraction,
                      min_contrast=settings.min_fabric_contrast)
        pts = np.array([[c.x, c.y] for c in image.candidates], dtype=np.int32).reshape(-1, 2)
        assert ann.left is not None and ann.right is not None
        left, right = (ann.left.x, ann.left.y), (ann.right.x, ann.right.y)
        yield Sample(
            annotation=ann, seg=seg.seg, mask=seg.mask,
            candidates=candidate_map(seg.mask.shape, pts),
            grasp=grasp_map(seg.mask.shape, [left, right], radius_px=settings.grasp_radius_px),
            left=left, right=right,
        )


def export_npz(annotations: list[Annotation], store: Store, settings: Settings,
               out: Path) -> int:
    """One NPZ per label plus index.json; returns the number written."""
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for s in samples(annotations, store, settings):
        name = f"{s.annotation.image_id:06d}_{s.annotation.id:06d}.npz"
        np.savez_compressed(
            out / name, seg=s.seg, mask=s.mask, candidates=s.candidates, grasp=s.grasp,
            points=np.array([s.left, s.right], dtype=np.int32),
        )
        index.append(_record(s.annotation, file=name))
    (out / "index.json").write_text(json.dumps({"count": len(index), "samples": index}, indent=1))
    return len(index)


def _record(ann: Annotation, **extra: object) -> dict[str, object]:
    return {
        "annotation_id": ann.id, "image_id": ann.image_id, "image_sha256": ann.image.sha256,
        "annotator": ann.annotator.name, "source": ann.source.value,
        "lead_time_s": ann.lead_time_s, "created_at": ann.created_at.isoformat() + "Z",
        # the label's outcome on the simulated cell (to weight or filter demonstrations by it)
        # and what became of a policy's suggestion
        "executed_reward": ann.execution.reward if ann.execution is not None else None,
        "suggested_by": ann.suggested_by, "suggestion_outcome": ann.suggestion_outcome, **extra,
    }


def coco_keypoints(annotations: list[Annotation], settings: Settings) -> dict[str, object]:
    """COCO keypoints: one category 'grasp_pair' with keypoints left then right."""
    images: dict[int, dict[str, object]] = {}
    anns = []
    for ann in annotations:
        image = ann.image
        images.setdefault(image.id, {
            "id": image.id, "file_name": f"{image.sha256}.png",
            "width": image.width, "height": image.height,
        })
        assert ann.left is not None and ann.right is not None
        pts = [(ann.left.x, ann.left.y), (ann.right.x, ann.right.y)]
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        anns.append({
            "id": ann.id, "image_id": image.id, "category_id": 1,
            "keypoints": [ann.left.x, ann.left.y, 2, ann.right.x, ann.right.y, 2],
            "num_keypoints": 2,
            "bbox": [min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)],
            "area": image.mask_area_px, "iscrowd": 0,
            "attributes": {"source": ann.source.value, "annotator": ann.annotator.name,
                           "lead_time_s": ann.lead_time_s, "coverage": image.coverage},
        })
    return {
        "info": {"description": "flatcell two-point flattening demonstrations",
                 "image_size": settings.image_size},
        "images": list(images.values()),
        "annotations": anns,
        "categories": [{"id": 1, "name": "grasp_pair", "supercategory": "fabric",
                        "keypoints": ["left", "right"], "skeleton": [[1, 2]]}],
    }

