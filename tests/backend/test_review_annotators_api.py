"""GET /api/annotations/annotators: who has live labels to review (the review page's filter),
with how many wait for a verdict; supervisors and admins only."""

from __future__ import annotations

import httpx

from tests.backend.test_annotation_api import label, nxt, seed


def test_annotators_with_their_pending_labels(as_role: dict[str, httpx.Client]) -> None:
    sup, dee, don = as_role["supervisor"], as_role["demonstrator"], as_role["demonstrator2"]
    seed(sup, 3)
    ids = [label(dee, nxt(dee)["task"]).json()["id"] for _ in range(2)]
    label(don, nxt(don)["task"])
    assert dee.post("/api/annotation/undo").status_code == 200  # undone: not counted
    r = sup.post(f"/api/annotations/{ids[0]}/review", json={"verdict": "accepted"})
    assert r.status_code == 200, r.text

    r = sup.get("/api/annotations/annotators")
    assert r.status_code == 200, r.text
    got = {a["annotator"]["name"]: (a["labels"], a["pending"]) for a in r.json()["data"]}
    assert got == {"dee": (1, 0), "don": (1, 1)}


def test_only_reviewers_list_them(as_role: dict[str, httpx.Client]) -> None:
    assert as_role["admin"].get("/api/annotations/annotators").status_code == 200
    for role in ("demonstrator", "client"):
        assert as_role[role].get("/api/annotations/annotators").status_code == 403
    assert as_role["anonymous"].get("/api/annotations/annotators").status_code == 401
