"""Jobs, trials and steps with snapshots and replay files, as a worker leaves them."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from pathlib import Path

from flatcell.db.models import Job, JobStatus, Step, Trial, utcnow
from flatcell.db.session import Database
from flatcell.storage import Store

STATE_BYTES = 10_000


@dataclass
class Made:
    job_id: int
    trial_id: int
    state_bytes: int = 0
    replay_bytes: int = 0
    replay_paths: list[Path] = field(default_factory=list)


def make_job(db: Database, status: JobStatus, *, finished_at: dt.datetime | None = None,
             parent_id: int | None = None) -> int:
    with db.session(write=True) as s:
        job = Job(kind="flatten", params={"trials": 1}, status=status, request_hash="0" * 64,
                  finished_at=finished_at, parent_id=parent_id)
        s.add(job)
        s.flush()
        return job.id


def make_trial(db: Database, store: Store, job_id: int, *, index: int = 0,
               status: str = "done", finished_at: dt.datetime | None = None,
               created_at: dt.datetime | None = None, steps: int = 3,
               replay_kb: int = 5) -> Made:
    """A trial with `steps` Step rows, each with a snapshot and a replay file."""
    with db.session(write=True) as s:
        trial = Trial(job_id=job_id, index=index, policy="random", policy_version="1",
                      fabric="I", tier="buckles", seed=index, status=status,
                      initial_coverage=0.5, finished_at=finished_at,
                      created_at=created_at or utcnow())
        s.add(trial)
        s.flush()
        made = Made(job_id=job_id, trial_id=trial.id)
        for k in range(steps):
            rel = Store.replay_rel(trial.id, k)
            path = store.path(rel)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(bytes([k % 256]) * (replay_kb * 1000 + k))
            made.replay_paths.append(path)
            made.replay_bytes += path.stat().st_size
            state = bytes([7]) * (STATE_BYTES + k)
            made.state_bytes += len(state)
            s.add(Step(trial_id=trial.id, index=k, status="ok", before_sha="a" * 64,
                       after_sha="b" * 64, coverage_before=0.5, coverage_after=0.6,
                       action_px=[1, 2, 3, 4], state=state, replay_file=rel))
        return made


def stored(db: Database, trial_id: int) -> list[tuple[bool, str | None]]:
    """(has a snapshot, replay_file) per step of a trial."""
    from sqlalchemy import select

    with db.session() as s:
        return [(state is not None, rel) for state, rel in s.execute(
            select(Step.state, Step.replay_file).where(Step.trial_id == trial_id)
            .order_by(Step.index))]
