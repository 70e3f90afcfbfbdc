"""Collect jobs with the shipped imitation policy → an rl job → a child policy with a critic,
on the real simulated cell, database, worker and HTTP API."""

from __future__ import annotations

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from flatcell.config import Settings
from flatcell.db.models import PolicyVersion, Step, TrainingMetric, Trial
from flatcell.db.session import Database
from flatcell.learning.rl_data import build_tuples
from flatcell.storage import Store
from tests.worker.test_learning_jobs import run_job

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]
IL = "learned/il@1"


def post_rl(client: httpx.Client, **params: object) -> httpx.Response:
    return client.post("/api/jobs", json={"kind": "rl", "params": params})


@pytest.mark.shipped  # il@1 with the shipped RL rounds
def test_a_round_from_collect_jobs(settings: Settings, db: Database,
                                   as_role: dict[str, httpx.Client]) -> None:
    common = {"policy": IL, "trials": 1, "max_ops": 1}
    explore = run_job(settings, db, "collect", {**common, "seed_start": 700,
                                                "explore_fraction": 1.0})
    # Two exploitation trials: the rl job holds a trial out (split_by_trial), and its training
    # needs an exploitation trial left.
    exploit = run_job(settings, db, "collect", {**common, "trials": 2, "seed_start": 710,
                                                "explore_fraction": 0.0})

    # One critic, not an ensemble of two (the ensemble's minimum: tests/flatcell/learning).
    job = run_job(settings, db, "rl", {"parent": IL, "collect_jobs": [explore, exploit],
                                       "name": "r", "pretrain_epochs": 1, "joint_epochs": 1,
                                       "batch": 4, "critics": 1})
    sup = as_role["supervisor"]
    with db.session() as s:
        row = s.scalar(select(PolicyVersion).where(PolicyVersion.name == "r"))
        assert row is not None and row.job_id == job and row.policy_name == "learned/r@1"
        assert row.config["parent"] == IL and row.config["critic"] is True
        trained_on = row.summary["dataset"]["tuples"]
        nets = set(s.scalars(select(TrainingMetric.network).where(
            TrainingMetric.policy_id == row.id)))
    assert {"critic", "actor", "critic_val"} <= nets
    curves = sup.get("/api/policies/learned/r@1/metrics").json()["data"]
    assert {p["name"] for p in curves if p["network"] == "critic"} == {
        "critic_loss", "mean_q", "batch_reward"}

    # The child acts with its actor, or lets its critic choose; the parent has no critic.
    other = run_job(settings, db, "flatten", {**common, "policy": "learned/r@1?decision=critic",
                                              "seed_start": 740})
    r = sup.post("/api/jobs", json={"kind": "flatten", "params": {
        **common, "policy": f"{IL}?decision=critic"}})
    assert r.status_code == 422 and "needs a policy with a critic" in r.json()["detail"]
    for option, says in (("wrinkle=true", "wrinkle=true needs a policy with a critic"),
                         ("guard=true", "guard=true needs a policy with a critic")):
        r = sup.post("/api/jobs", json={"kind": "flatten", "params": {
            **common, "policy": f"{IL}?{option}"}})
        assert r.status_code == 422 and says in r.json()["detail"], r.text
    r = sup.post("/api/jobs", json={"kind": "flatten", "params": {
        **common, "policy": "learned/r@1?wrinkle=true&decision=an"}})
    assert r.status_code == 422 and "needs decision=critic" in r.json()["detail"], r.text

    # The dataset is the named jobs' executed steps, and nothing of another job's (the child's
    # flatten job's steps are in the database too).
    with db.session() as s:
        data, stats = build_tuples(s, Store(settings.data_dir), settings, [explore, exploit],
                                   image_size=64, crop_side=160)
        theirs = set(s.scalars(select(Trial.id).where(Trial.job_id.in_([explore, exploit]))))
        executed = s.scalar(select(func.count(Step.id)).join(Trial).where(
            Trial.job_id.in_([explore, exploit]), Step.reward.is_not(None)))
        explored = s.scalar(select(func.count(Step.id)).join(Trial).where(
            Trial.job_id == explore, Step.reward.is_not(None)))
        assert s.scalar(select(func.count(Step.id)).join(Trial).where(
            Trial.job_id == other, Step.reward.is_not(None)))
    assert set(data.trial_ids.tolist()) <= theirs and len(data) == executed == stats.tuples
    assert stats.tuples == trained_on
    assert stats.explored == explored == int(data.explored.sum()) and stats.exploited >= 1
    assert np.all((data.action >= -0.1) & (data.action <= 1.1))
    # Exploration tuples executed the policy's pair plus noise; exploitation ones the pair.
    assert np.allclose(data.action[~data.explored], data.policy_action[~data.explored])
    assert not np.allclose(data.action[data.explored], data.policy_action[data.explored])

    r = post_rl(sup, parent="learned/nope@1", collect_jobs=[explore])
    assert r.status_code == 422 and "unknown policy 'learned/nope@1'" in r.json()["detail"]
    r = post_rl(sup, parent="random", collect_jobs=[explore])
    assert r.status_code == 422 and "must be a learned policy" in r.json()["detail"]
    r = post_rl(sup, parent=IL, collect_jobs=[other])
    assert r.status_code == 422 and f"job {other} is a flatten job" in r.json()["detail"]
    r = post_rl(sup, parent=IL, collect_jobs=[99999])
    assert r.status_code == 422 and "collect job 99999 does not exist" in r.json()["detail"]
    queued = sup.post("/api/jobs", json={"kind": "collect", "params": {**common,
                                                                      "seed_start": 730}})
    r = post_rl(sup, parent=IL, collect_jobs=[queued.json()["id"]])
    assert r.status_code == 422 and "no executed steps" in r.json()["detail"]
    sup.post(f"/api/jobs/{queued.json()['id']}/cancel")

    # Round 2 starts from the child's critic: no pre-training unless asked for.
    run_job(settings, db, "rl", {"parent": "learned/r@1", "collect_jobs": [exploit],
                                 "name": "r", "joint_epochs": 1, "batch": 4})
    with db.session() as s:
        second = s.scalar(select(PolicyVersion).where(PolicyVersion.name == "r",
                                                      PolicyVersion.version == 2))
        assert second is not None and second.config["parent"] == "learned/r@1"
        assert second.summary["pretrain_iterations"] == 0
