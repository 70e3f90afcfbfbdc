"""Pre-annotation and executed labels over HTTP: the suggester's pair in the task, the outcome
recorded with the label, the execution endpoints, the labellers panel."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from sqlalchemy import select

from flatcell.config import Settings
from flatcell.db.models import Annotation, Image, Job, LabelExecution
from flatcell.db.session import Database
from flatcell.policies.registry import learned_policy
from tests.backend.test_annotation_api import nxt, seed
from tests.conftest import Keys
from tests.helpers import client, running_server

SUGGESTER = "learned/il@1"


pytestmark = pytest.mark.shipped  # the suggester is a shipped policy


@pytest.fixture
def suggesting(settings: Settings, keys: Keys, db: Database) -> Iterator[str]:
    with db.session() as s:
        assert learned_policy(s, SUGGESTER) is not None
    with running_server(settings.model_copy(update={"suggester": SUGGESTER})) as base:
        yield base


def test_the_task_carries_the_suggesters_pair_and_the_label_records_the_outcome(
        suggesting: str, keys: Keys, db: Database) -> None:
    with client(suggesting, keys.supervisor) as sup, client(suggesting, keys.demonstrator) as dee:
        seed(sup, 3)
        outcomes = []
        for n in range(3):
            task = nxt(dee)["task"]
            s = task["suggestion"]
            assert s is not None and s["policy"] == SUGGESTER
            cands = {c["id"]: c for c in task["image"]["candidates"]}
            assert cands[s["left_candidate_id"]]["side"] == "left"
            assert cands[s["right_candidate_id"]]["side"] == "right"
            left, right = s["left_candidate_id"], s["right_candidate_id"]
            if n == 1:  # moved: the right point to its nearest other right candidate
                r0 = cands[right]
                others = (c for c in cands.values() if c["side"] == "right" and c["id"] != right)
                right = min(others, key=lambda c: (c["x"] - r0["x"]) ** 2
                            + (c["y"] - r0["y"]) ** 2)["id"]
            if n == 2:  # replaced: the left point by the farthest left candidate
                l0 = cands[left]
                left = max((c for c in cands.values() if c["side"] == "left"),
                           key=lambda c: (c["x"] - l0["x"]) ** 2 + (c["y"] - l0["y"]) ** 2)["id"]
            r = dee.post("/api/annotation/submit", json={
                "lease_token": task["lease_token"], "left_candidate_id": left,
                "right_candidate_id": right, "suggestion": s})
            assert r.status_code == 201, r.text
            body = r.json()
            assert body["suggested_by"] == SUGGESTER
            assert body["execution_url"] is None  # uploads have no simulated start
            outcomes.append((body["suggestion_outcome"], body["suggestion_moved_px"]))
        assert outcomes[0] == ("accepted", 0.0)
        assert outcomes[1][0] == "moved" and 0 < outcomes[1][1] <= 12
        assert outcomes[2][0] == "replaced" and outcomes[2][1] > 12

        panel = sup.get("/api/annotation/labellers")
        assert panel.status_code == 200, panel.text
        (row,) = panel.json()["data"]
        assert row["annotator"]["name"] == "dee" and row["labels"] == 3
        assert (row["suggested"], row["accepted"], row["moved"], row["replaced"]) == (3, 1, 1, 1)
        assert dee.get("/api/annotation/labellers").status_code == 403


def test_a_bad_suggestion_is_a_422_and_writes_nothing(
        as_role: dict[str, httpx.Client], db: Database) -> None:
    sup, dee = as_role["supervisor"], as_role["demonstrator"]
    seed(sup, 2)
    task = nxt(dee)["task"]
    assert task["suggestion"] is None  # no suggester set
    cands = task["image"]["candidates"]
    left = next(c["id"] for c in cands if c["side"] == "left")
    right = next(c["id"] for c in cands if c["side"] == "right")
    other = nxt(dee, [task["image"]["id"]])["task"]["image"]["candidates"][0]["id"]
    for bad, words in (({"policy": "learned/il@1", "left_candidate_id": right,
                         "right_candidate_id": right}, "suggested left point must be a left"),
                       ({"policy": "learned/il@1", "left_candidate_id": other,
                         "right_candidate_id": right}, "suggested candidate"),
                       ({"policy": "", "left_candidate_id": left,
                         "right_candidate_id": right}, "policy")):
        r = dee.post("/api/annotation/submit", json={
            "lease_token": task["lease_token"], "left_candidate_id": left,
            "right_candidate_id": right, "suggestion": bad})
        assert r.status_code == 422, r.text
        assert words in r.json()["detail"]
    with db.session() as s:
        assert s.scalars(select(Annotation)).all() == []


def test_a_label_on_a_simulated_image_queues_its_execution(
        as_role: dict[str, httpx.Client], db: Database) -> None:
    sup, dee, don = as_role["supervisor"], as_role["demonstrator"], as_role["demonstrator2"]
    seed(sup, 1)
    with db.session(write=True) as s:  # as a generate job leaves it
        image = s.scalars(select(Image)).one()
        image.source, image.sim_seed, image.sim_fabric, image.sim_tier = "sim", 5, "I", "buckles"
    task = nxt(dee)["task"]
    cands = task["image"]["candidates"]
    left = next(c["id"] for c in cands if c["side"] == "left")
    right = next(c["id"] for c in cands if c["side"] == "right")
    r = dee.post("/api/annotation/submit", json={
        "lease_token": task["lease_token"], "left_candidate_id": left,
        "right_candidate_id": right})
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    assert r.json()["execution_url"] == f"/api/annotation/executions/{aid}"
    e = dee.get(f"/api/annotation/executions/{aid}")
    assert e.status_code == 200, e.text
    assert e.json()["status"] == "queued" and e.json()["before_url"] is None
    assert dee.get(f"/api/annotation/executions/{aid}/after.png").status_code == 404
    assert don.get(f"/api/annotation/executions/{aid}").status_code == 404  # not theirs
    assert sup.get(f"/api/annotation/executions/{aid}").status_code == 200
    assert dee.get("/api/annotation/executions/99999").status_code == 404
    with db.session() as s:
        row = s.scalars(select(LabelExecution)).one()
        job = s.get(Job, row.job_id)
        assert job is not None and (job.kind, job.priority) == ("execute-label", 100)
    # undone before a worker began: its execution is not run
    assert dee.post("/api/annotation/undo").status_code == 200
    assert dee.get(f"/api/annotation/executions/{aid}").json()["status"] == "cancelled"
    with db.session() as s:
        job = s.get(Job, row.job_id)
        assert job is not None and job.status.value == "cancelled"
    # the dashboard's list leaves the internal job out unless asked for by kind
    assert sup.get("/api/jobs").json()["count"] == 0
    listed = sup.get("/api/jobs", params={"kind": "execute-label"}).json()
    assert [j["params"] for j in listed["data"]] == [{"annotation_id": aid}]
    # clients cannot queue the internal kind themselves
    r = as_role["client"].post("/api/jobs", json={"kind": "execute-label",
                                                   "params": {"annotation_id": aid}})
    assert r.status_code == 422 and "queued by flatcell" in r.json()["detail"]
