"""The job API without a worker: create (202, Location, Idempotency-Key), read, cancel, refuse."""

from __future__ import annotations

import httpx
import pytest
from sqlalchemy import func, select

from flatcell.db.models import Job
from flatcell.db.session import Database

FLATTEN = {"kind": "flatten", "params": {"policy": "random", "trials": 2, "max_ops": 3}}


def job_count(db: Database) -> int:
    with db.session() as s:
        return s.scalar(select(func.count(Job.id))) or 0


def test_create_returns_202_with_location(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["client"].post("/api/jobs", json=FLATTEN)
    assert r.status_code == 202
    job = r.json()
    assert r.headers["location"] == f"/api/jobs/{job['id']}"
    assert job["status"] == "queued" and job["progress_total"] == 2
    assert job["params"]["fabric"] == "I" and job["params"]["max_ops"] == 3  # defaults filled
    got = as_role["supervisor"].get(r.headers["location"]).json()
    assert got["id"] == job["id"]
    listed = as_role["admin"].get("/api/jobs", params={"status": "queued"}).json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == job["id"]


def test_idempotency_key(as_role: dict[str, httpx.Client], db: Database) -> None:
    c = as_role["client"]
    first = c.post("/api/jobs", json=FLATTEN, headers={"Idempotency-Key": "abc-1"})
    again = c.post("/api/jobs", json=FLATTEN, headers={"Idempotency-Key": "abc-1"})
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"]
    assert again.headers["idempotent-replayed"] == "true"
    other = {"kind": "flatten", "params": {"policy": "random", "trials": 3}}
    r = c.post("/api/jobs", json=other, headers={"Idempotency-Key": "abc-1"})
    assert r.status_code == 422 and "different job body" in r.json()["detail"]
    assert job_count(db) == 1


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"kind": "dance", "params": {}}, "unknown job kind 'dance'"),
        ({"kind": "generate", "params": {"count": -5}},
         "count: Input should be greater than or equal to 1"),
        ({"kind": "flatten", "params": {"policy": "magic", "trials": 2}}, "unknown policy 'magic'"),
        ({"kind": "flatten", "params": {"policy": "random", "trials": 0}}, "trials"),
        ({"kind": "collect", "params": {"policy": "random", "trials": 2, "sigma_px": -1}},
         "sigma_px"),
        ({"kind": "evaluate", "params": {"policies": []}}, "policies"),
        ({"kind": "flatten", "params": {"policy": "random", "trials": 1, "fabric": "V"}}, "fabric"),
        ({"kind": "flatten", "params": {"policy": "random", "trials": 1, "colour": "red"}},
         "colour"),
        ({"params": {}}, "kind"),
    ],
)
def test_bad_bodies_are_422_and_create_nothing(as_role: dict[str, httpx.Client], db: Database,
                                               body: dict, message: str) -> None:
    r = as_role["client"].post("/api/jobs", json=body)
    assert r.status_code == 422, r.text
    assert message in r.json()["detail"]
    assert job_count(db) == 0


def test_demonstrators_cannot_reach_jobs(as_role: dict[str, httpx.Client]) -> None:
    demo = as_role["demonstrator"]
    assert demo.post("/api/jobs", json=FLATTEN).status_code == 403
    assert demo.get("/api/jobs").status_code == 403
    assert demo.get("/api/evaluations").status_code == 403
    assert as_role["anonymous"].get("/api/jobs").status_code == 401


def test_cancel_a_queued_job_and_refuse_twice(as_role: dict[str, httpx.Client]) -> None:
    c = as_role["client"]
    job = c.post("/api/jobs", json=FLATTEN).json()
    r = c.post(f"/api/jobs/{job['id']}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "cancelled"
    r = c.post(f"/api/jobs/{job['id']}/cancel")
    assert r.status_code == 409 and "already cancelled" in r.json()["detail"]
    assert c.post("/api/jobs/9999/cancel").status_code == 404
    assert c.get("/api/jobs/9999").json()["detail"] == "job 9999 does not exist"
