"""A job's error is written for its client: what failed, in words; no traceback, no paths."""

from __future__ import annotations

import pytest

from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus
from flatcell.db.session import Database
from flatcell.errors import unexpected_error, without_paths
from flatcell.jobs.service import create_job
from flatcell.policies.registry import learned_policy
from worker.runner import Worker

pytestmark = pytest.mark.timeout(240)


@pytest.mark.shipped
def test_a_truncated_checkpoint_fails_the_job_in_words(settings: Settings, db: Database) -> None:
    with db.session(write=True) as s:
        row = learned_policy(s, "learned/il@1")
        assert row is not None
        path = settings.data_dir / row.checkpoint
        path.write_bytes(path.read_bytes()[:1000])  # a copy cut short (a full disk, a crash)
        job_id = create_job(s, "flatten", {"policy": "learned/il@1", "trials": 1, "max_ops": 1},
                            created_by=None)[0].id
    worker = Worker(settings.model_copy(update={"viewer_enabled": False}))
    worker.run(exit_when_idle=True)
    with db.session() as s:
        job = s.get(Job, job_id)
        assert job is not None and job.status == JobStatus.failed
        error = job.error or ""
    assert error.startswith("checkpoint learned/il@1 is unreadable"), error
    assert "Traceback" not in error and str(settings.data_dir) not in error
    assert "/" not in error.replace("learned/il@1", "")  # no path of the server's disk


def test_an_unforeseen_error_names_its_kind_without_the_servers_paths() -> None:
    exc = OSError(22, "Invalid argument", "/srv/flatcell/data/checkpoints/rl-v1.pt")
    said = unexpected_error(exc)
    assert said.startswith("unexpected error (OSError: [Errno 22] Invalid argument: ")
    assert "rl-v1.pt" in said and "/srv" not in said and "log" in said
    assert without_paths("see /a/b/c.txt and /x/y") == "see c.txt and y"
