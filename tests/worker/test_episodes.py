"""A job's trials: its policy loaded once per job (not per trial, and not for a finished trial),
each step image encoded once, each observation perceived once."""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from sqlalchemy import select

import worker.episodes as episodes
from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus, Step, Trial
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from flatcell.policies.learned import LearnedPolicy
from flatcell.policies.registry import PolicyCache
from flatcell.policies.shipped import register_shipped
from flatcell.storage import Store
from worker.context import JobContext
from worker.runner import Worker

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]

TRIALS = 2  # the first trial and a later one, which resets the policy


def test_a_job_loads_its_policy_once_and_encodes_and_perceives_each_image_once(
        settings: Settings, db: Database, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: dict[str, int] = {"load": 0, "reset": 0, "encode": 0, "see": 0}

    def counting(what: str, fn: Any) -> Any:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            calls[what] += 1
            return fn(*args, **kwargs)
        return wrapped

    monkeypatch.setattr(LearnedPolicy, "__init__", counting("load", LearnedPolicy.__init__))
    monkeypatch.setattr(LearnedPolicy, "reset", counting("reset", LearnedPolicy.reset))
    monkeypatch.setattr(episodes, "encode_png", counting("encode", episodes.encode_png))
    seeing = episodes.seeing
    monkeypatch.setattr(episodes, "seeing",
                        lambda *a, **kw: counting("see", seeing(*a, **kw)))
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
        job_id = create_job(s, "flatten", {"policy": "learned/il@1", "trials": TRIALS,
                                           "max_ops": 2}, created_by=None)[0].id
    Worker(settings.model_copy(update={"viewer_enabled": False})).run(exit_when_idle=True)
    with db.session() as s:
        job = s.get(Job, job_id)
        assert job is not None
        assert job.status == JobStatus.succeeded, job.error
        trials = list(s.scalars(select(Trial).where(Trial.job_id == job_id)))
        steps = list(s.scalars(select(Step).where(Step.trial_id.in_([t.id for t in trials]))))
    assert len(trials) == TRIALS and steps
    # One load for the job; each later trial resets it (the constructor resets once itself).
    assert calls["load"] == 1 and calls["reset"] == 1 + (TRIALS - 1)
    # Each trial's first image, then one per step carried out (an after is the next before).
    new_images = TRIALS + sum(st.after_sha is not None for st in steps)
    assert calls["encode"] == new_images and calls["see"] == new_images
    by_trial = {t.id: sorted((st for st in steps if st.trial_id == t.id), key=lambda st: st.index)
                for t in trials}
    for trial_steps in by_trial.values():
        for a, b in itertools.pairwise(trial_steps):
            assert b.before_sha == (a.after_sha or a.before_sha)
    store = Store(settings.data_dir)
    assert all(store.step_path(st.before_sha).is_file() for st in steps)

    # A finished trial is returned as it is: no cell, no policy loaded.
    def refuse(*_: object) -> Any:
        raise AssertionError("a finished trial needs neither a cell nor its policy")

    ctx = JobContext(db=db, settings=settings, store=store, worker_id="t", job_id=job_id,
                     get_cell=refuse, _policies=PolicyCache(refuse))
    spec = episodes.TrialSpec(index=0, policy="learned/il@1", fabric="I", tier="buckles",
                              seed=trials[0].seed, max_ops=2)
    done = episodes.run_trial(ctx, job_id, spec)
    assert done.id == next(t.id for t in trials if t.index == 0) and done.status != "running"


def test_a_generate_job_stores_each_render_once(settings: Settings, db: Database) -> None:
    from flatcell.db.models import Image
    from flatcell.images import read_png

    with db.session(write=True) as s:
        create_job(s, "generate", {"count": 2, "seed_start": 740}, created_by=None)
    Worker(settings.model_copy(update={"viewer_enabled": False})).run(exit_when_idle=True)
    store = Store(settings.data_dir)
    with db.session() as s:
        shas = list(s.scalars(select(Image.sha256)))
    assert len(shas) == 2
    assert sorted(store.images.rglob("*.png")) == sorted(store.image_path(h) for h in shas)
    assert all(read_png(store.image_path(h)).shape == (256, 256, 3) for h in shas)
    assert not store.originals.exists() or not any(store.originals.rglob("*"))
