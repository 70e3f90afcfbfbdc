"""GET /api/jobs?has_trials=: the dashboard opens on the newest job that has trials to show."""

from __future__ import annotations

import httpx

from flatcell.db.models import Trial
from flatcell.db.session import Database


def test_filter_jobs_by_whether_they_have_trials(as_role: dict[str, httpx.Client],
                                                 db: Database) -> None:
    sup = as_role["supervisor"]
    flatten = sup.post("/api/jobs", json={"kind": "flatten", "params": {
        "policy": "random", "trials": 2}}).json()["id"]
    generate = sup.post("/api/jobs", json={"kind": "generate", "params": {"count": 2}}).json()["id"]
    with db.session(write=True) as s:
        s.add(Trial(job_id=flatten, index=0, policy="random", policy_version="1", fabric="I",
                    tier="buckles", seed=0, initial_coverage=0.6, status="running"))

    def ids(query: str) -> list[int]:
        r = sup.get(f"/api/jobs{query}")
        assert r.status_code == 200, r.text
        return [j["id"] for j in r.json()["data"]]

    assert ids("") == [generate, flatten]
    assert ids("?has_trials=true") == [flatten]
    assert ids("?has_trials=true&limit=1") == [flatten]
    assert ids("?has_trials=false") == [generate]
    r = sup.get("/api/jobs?has_trials=maybe")
    assert r.status_code == 422 and "has_trials" in r.json()["detail"]
