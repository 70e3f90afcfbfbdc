"""Oracle labels → a train job → a registered policy version → a flatten trial with it."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import (
    Annotation,
    AnnotationSource,
    PolicyVersion,
    TrainingMetric,
)
from flatcell.db.session import Database
from flatcell.errors import InvalidInput
from flatcell.jobs.service import create_job
from tests.worker.helpers import run_job

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(300)]


def test_label_train_register_and_act(settings: Settings, db: Database, as_role) -> None:  # type: ignore[no-untyped-def]
    # Two images: the fewest a train job takes (one to learn from, one held out).
    run_job(settings, db, "label-oracle", {"count": 2, "seed_start": 900})
    with db.session() as s:
        oracle = s.scalar(select(func.count(Annotation.id))
                          .where(Annotation.source == AnnotationSource.oracle))
    assert oracle == 2
    # Oracle labels are not human labels: the page still offers both images.
    progress = as_role["demonstrator"].get("/api/annotation/progress").json()
    assert progress["remaining"] == 2

    job_id = run_job(settings, db, "train", {"name": "tiny", "image_size": 32, "pn_width": 4,
                                             "pn_epochs": 2, "an_epochs": 3,
                                             "proj_from_epoch": 2, "sources": ["oracle"]})
    with db.session() as s:
        row = s.scalar(select(PolicyVersion))
        assert row is not None and row.policy_name == "learned/tiny@1" and row.job_id == job_id
        assert (settings.data_dir / row.checkpoint).exists()
        names = set(s.scalars(select(TrainingMetric.name).where(TrainingMetric.network == "an")))
    assert {"train_loss", "val_loss", "val_mse", "val_outside"} <= names
    curves = as_role["supervisor"].get("/api/policies/learned/tiny@1/metrics").json()
    assert {p["epoch"] for p in curves["data"] if p["network"] == "an"} == {1, 2, 3}
    listed = {p["name"] for p in as_role["client"].get("/api/policies").json()["data"]}
    assert {"random", "wrinkle", "oracle", "learned/tiny@1"} <= listed

    run_job(settings, db, "flatten", {"policy": "learned/tiny@1", "trials": 1, "max_ops": 1,
                                      "seed_start": 901})
    # The ablation: the same PN, an AN without the projection loss.
    run_job(settings, db, "train", {"name": "tiny", "image_size": 32, "pn_width": 4,
                                    "pn_epochs": 1, "an_epochs": 2, "use_projection": False,
                                    "sources": ["oracle"], "pn_from": "learned/tiny@1"})
    with db.session() as s:
        second = s.scalar(select(PolicyVersion).where(PolicyVersion.version == 2))
        assert second is not None and second.summary["pn_from"] == "learned/tiny@1"
        assert second.config["use_projection"] is False
    with db.session(write=True) as s, pytest.raises(InvalidInput, match="no trained checkpoint"):
        create_job(s, "flatten", {"policy": "learned/tiny@9", "trials": 1}, created_by=None)
    r = as_role["client"].post("/api/jobs", json={"kind": "train", "params": {"image_size": 40}})
    assert r.status_code == 422 and "multiple of 16" in r.json()["detail"]
