"""A submitted label on a simulated image is executed on the simulated cell from its start:
an urgent job that an idle worker claims first and a busy one runs between two operations."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from sqlalchemy import select

from flatcell.annotation import service
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.models import Annotator, Image, Job, JobStatus, LabelExecution, Step, Trial
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.images import read_png
from flatcell.jobs.service import create_job
from flatcell.storage import Store
from tests.worker.helpers import wait_for
from worker.runner import Worker

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(300)]


@pytest.fixture
def quiet(settings: Settings) -> Settings:
    return settings.model_copy(update={"viewer_enabled": False})


def submit(db: Database, kind: str, **params: object) -> int:
    with db.session(write=True) as s:
        return create_job(s, kind, params, created_by=None)[0].id


def label_next(db: Database, who: str, settings: Settings) -> int:
    """The demonstrator labels the next image with its first left and last right candidate."""
    with db.session(write=True) as s:
        user = s.scalar(select(Annotator).where(Annotator.name == who))
        assert user is not None
        image = service.next_image(s, user, labels_per_image=1, lease_seconds=60)
        assert image is not None and image.lease_token is not None
        left = next(c for c in image.candidates if c.side.value == "left")
        right = [c for c in image.candidates if c.side.value == "right"][-1]
        return service.submit_label(s, user, lease_token=image.lease_token,
                                    left_candidate_id=left.id, right_candidate_id=right.id,
                                    spacing_px=settings.candidate_spacing_px).id


def test_generate_stores_starts_and_a_label_is_executed_from_it(
        quiet: Settings, db: Database, store: Store) -> None:
    submit(db, "generate", count=1, seed_start=700)
    with db.session(write=True) as s:
        create_key(s, "dee", "demonstrator")
    assert Worker(quiet, lease_s=5).run(exit_when_idle=True) == 1
    with db.session() as s:
        starts = [(i.sim_seed, i.sim_fabric, i.sim_tier) for i in
                  s.scalars(select(Image).order_by(Image.id))]
    assert starts == [(700, "I", "buckles")]

    annotation_id = label_next(db, "dee", quiet)
    with db.session() as s:
        row = s.scalar(select(LabelExecution).where(
            LabelExecution.annotation_id == annotation_id))
        assert row is not None and row.status == "queued"
        job = s.get(Job, row.job_id)
        assert job is not None and job.kind == "execute-label" and job.priority == 100
    assert Worker(quiet, lease_s=5).run(exit_when_idle=True) == 1
    with db.session() as s:
        row = s.scalar(select(LabelExecution).where(
            LabelExecution.annotation_id == annotation_id))
        assert row is not None and row.status == "done", row and row.error
        image = row.annotation.image
        # the start the cell came back to is the image that was labelled
        assert row.coverage_before == pytest.approx(image.coverage, abs=1e-6)
        assert row.reward is not None and np.isfinite(row.reward)
        assert row.coverage_after is not None and row.stop_reason is not None
        assert row.before_sha is not None and row.after_sha is not None
        before = read_png(store.step_path(row.before_sha))
        assert np.array_equal(before, read_png(store.image_path(image.sha256)))
        job = s.get(Job, row.job_id)
        assert job is not None and job.status == JobStatus.succeeded
        assert job.result["reward"] == row.reward  # type: ignore[index]


def test_clients_cannot_queue_internal_jobs(db: Database) -> None:
    with db.session(write=True) as s, pytest.raises(InvalidInput, match="queued by flatcell"):
        create_job(s, "execute-label", {"annotation_id": 1}, created_by=None)


def coverages(db: Database, job_id: int) -> list[float | None]:
    with db.session() as s:
        return [st.coverage_after for st in s.scalars(
            select(Step).join(Trial).where(Trial.job_id == job_id).order_by(Step.index))]


def test_a_busy_worker_executes_a_label_between_operations_and_its_trial_is_unchanged(
        quiet: Settings, db: Database) -> None:
    submit(db, "generate", count=1, seed_start=710)
    with db.session(write=True) as s:
        create_key(s, "dee", "demonstrator")
    Worker(quiet, lease_s=5).run(exit_when_idle=True)
    # Three operations: the label queued after the first runs before the last.
    params = {"policy": "random", "trials": 1, "max_ops": 3, "seed_start": 5}
    alone = submit(db, "flatten", **params)
    Worker(quiet, lease_s=5).run(exit_when_idle=True)

    busy = submit(db, "flatten", **params)
    stop = threading.Event()
    worker = Worker(quiet, lease_s=5)
    thread = threading.Thread(target=worker.run, kwargs={"stop": stop, "exit_when_idle": True})
    thread.start()
    try:
        wait_for(lambda: len(coverages(db, busy)) >= 1, 120, "the flatten job's first step")
        annotation_id = label_next(db, "dee", quiet)

        def executed() -> bool:
            with db.session() as s:
                row = s.scalar(select(LabelExecution).where(
                    LabelExecution.annotation_id == annotation_id))
                return row is not None and row.status == "done"

        wait_for(executed, 120, "the label's execution")
        with db.session() as s:
            flatten = s.get(Job, busy)
            assert flatten is not None and flatten.status == JobStatus.running  # it waited
    finally:
        thread.join(timeout=200)
        stop.set()
    with db.session() as s:
        assert s.get(Job, busy).status == JobStatus.succeeded  # type: ignore[union-attr]
    # the cell was put back after the label: the trial is the one it would have been
    assert coverages(db, busy) == coverages(db, alone)


def test_label_oracle_on_queued_images_reports_the_labels_it_added(
        quiet: Settings, db: Database) -> None:
    submit(db, "generate", count=1, seed_start=730)
    labelled = submit(db, "label-oracle", count=1, seed_start=730)
    Worker(quiet, lease_s=5).run(exit_when_idle=True)
    with db.session() as s:
        job = s.get(Job, labelled)
        assert job is not None and job.result == {"images_added": 0, "labels_added": 1}
