"""The labellers panel's figures, on a real database: agreement between people and with the
oracle, median seconds, the executed labels' reward, suggestion outcomes."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from flatcell.annotation import labellers, service
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.models import Annotator, Image, LabelExecution, Side
from flatcell.db.session import Database
from flatcell.ingest import ingest
from flatcell.storage import Store
from tests.helpers import fabric_png


def test_agreement_speed_reward_and_suggestions(settings: Settings, db: Database,
                                                 store: Store) -> None:
    with db.session(write=True) as s:
        images = [ingest(s, store, fabric_png(300 + i), settings, source="upload")[0]
                  for i in range(2)]
        for name in ("ann", "bob"):
            create_key(s, name, "demonstrator")
    with db.session(write=True) as s:
        ann, bob = (s.scalar(select(Annotator).where(Annotator.name == n)) for n in ("ann", "bob"))
        assert ann is not None and bob is not None
        first = s.get(Image, images[0].id)
        assert first is not None
        left = [c for c in first.candidates if c.side == Side.left]
        right = [c for c in first.candidates if c.side == Side.right]

        def label(who: Annotator, image_id: int, li: int, ri: int, seconds: float,
                  suggest: tuple[int, int] | None = None) -> int:
            image = service.next_image(s, who, labels_per_image=2, lease_seconds=60,
                                       exclude=tuple(i.id for i in images if i.id != image_id))
            assert image is not None and image.id == image_id and image.lease_token
            cands = {Side.left: [c for c in image.candidates if c.side == Side.left],
                     Side.right: [c for c in image.candidates if c.side == Side.right]}
            sug = None if suggest is None else service.Suggested(
                "learned/il@1", cands[Side.left][suggest[0]].id, cands[Side.right][suggest[1]].id)
            return service.submit_label(
                s, who, lease_token=image.lease_token,
                left_candidate_id=cands[Side.left][li].id,
                right_candidate_id=cands[Side.right][ri].id, lead_time_s=seconds,
                suggestion=sug).id

        a1 = label(ann, first.id, 0, 0, 2.0, suggest=(0, 0))  # accepted
        label(bob, first.id, 0, 0, 4.0)  # the same pair as ann
        label(ann, images[1].id, 0, 0, 3.0, suggest=(0, 1))
        label(bob, images[1].id, 1, 0, 6.0)  # another left point
        service.record_oracle_label(s, first, (left[0].x, left[0].y), (right[1].x, right[1].y))
        s.add(LabelExecution(annotation_id=a1, status="done", reward=0.5))
    with db.session() as s:
        rows = {r.annotator.name: r for r in labellers.figures(s)}
    assert set(rows) == {"ann", "bob"}  # the oracle is no labeller
    a, b = rows["ann"], rows["bob"]
    assert (a.labels, a.median_lead_time_s, b.median_lead_time_s) == (2, 2.5, 5.0)
    assert (a.shared_images, a.pair_agreement) == (2, 0.5)
    assert a.mean_point_distance_px is not None and a.mean_point_distance_px > 0
    assert (a.oracle_images, a.oracle_agreement) == (1, 0.0)  # the oracle took right[1]
    assert a.oracle_distance_px == pytest.approx(
        float(((right[0].x - right[1].x) ** 2 + (right[0].y - right[1].y) ** 2) ** 0.5) / 2,
        abs=0.01)
    assert (a.executed, a.mean_reward, b.executed, b.mean_reward) == (1, 0.5, 0, None)
    assert (a.suggested, a.accepted, a.moved + a.replaced, b.suggested) == (2, 1, 1, 0)


def test_training_can_leave_out_human_labels_by_their_executed_reward(
        settings: Settings, db: Database, store: Store) -> None:
    from flatcell.db.models import AnnotationSource
    from flatcell.export import exportable

    with db.session(write=True) as s:
        for i in range(3):
            ingest(s, store, fabric_png(320 + i), settings, source="upload")
        create_key(s, "ann", "demonstrator")
    with db.session(write=True) as s:
        ann = s.scalar(select(Annotator).where(Annotator.name == "ann"))
        assert ann is not None
        ids = []
        for _ in range(3):
            image = service.next_image(s, ann, labels_per_image=1, lease_seconds=60)
            assert image is not None and image.lease_token
            le = next(c for c in image.candidates if c.side == Side.left)
            ri = next(c for c in image.candidates if c.side == Side.right)
            ids.append(service.submit_label(s, ann, lease_token=image.lease_token,
                                            left_candidate_id=le.id, right_candidate_id=ri.id).id)
        s.add_all([LabelExecution(annotation_id=ids[0], status="done", reward=0.8),
                   LabelExecution(annotation_id=ids[1], status="done", reward=-0.2)])
    human = (AnnotationSource.human,)
    with db.session() as s:
        assert [a.id for a in exportable(s, sources=human)] == ids
        # the low-reward label goes; the one never executed stays
        assert [a.id for a in exportable(s, sources=human, min_human_reward=0.1)] == \
            [ids[0], ids[2]]
        from flatcell.export import export_npz

        export_npz(exportable(s, sources=human), store, settings, settings.data_dir / "npz")
    import json

    index = json.loads((settings.data_dir / "npz" / "index.json").read_text())
    assert [r["executed_reward"] for r in index["samples"]] == [0.8, -0.2, None]
