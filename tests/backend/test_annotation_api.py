"""The labelling loop over HTTP: leases, labels, skips, undo, progress, and the refusals."""

from __future__ import annotations

import datetime as dt

import httpx
import pytest
from sqlalchemy import func, select, update

from flatcell.config import Settings
from flatcell.db.models import Annotation, Image
from flatcell.db.session import Database
from tests.backend.test_images_api import upload
from tests.helpers import client, fabric_png, running_server


def seed(c: httpx.Client, n: int) -> list[int]:
    r = upload(c, *[(f"f{i}.png", fabric_png(100 + i)) for i in range(n)])
    assert r.status_code == 201, r.text
    return [d["id"] for d in r.json()["data"]]


def nxt(c: httpx.Client, exclude: list[int] | None = None) -> dict:
    r = c.post("/api/annotation/next", json={"exclude": exclude or []})
    assert r.status_code == 200, r.text
    return r.json()


def pick(task: dict) -> tuple[int, int]:
    cands = task["image"]["candidates"]
    left = next(c["id"] for c in cands if c["side"] == "left")
    right = next(c["id"] for c in cands if c["side"] == "right")
    return left, right


def label(c: httpx.Client, task: dict, **extra: object) -> httpx.Response:
    left, right = pick(task)
    return c.post("/api/annotation/submit", json={
        "lease_token": task["lease_token"], "left_candidate_id": left,
        "right_candidate_id": right, **extra})


def annotation_count(db: Database) -> int:
    with db.session() as s:
        return s.scalar(select(func.count(Annotation.id))) or 0


def test_label_then_next_image(as_role: dict[str, httpx.Client], db: Database) -> None:
    ids = seed(as_role["supervisor"], 2)
    demo = as_role["demonstrator"]
    first = nxt(demo)
    assert first["progress"] == {"labelled": 0, "skipped": 0, "remaining": 2, "total_images": 2}
    task = first["task"]
    assert task["image"]["id"] == ids[0]
    r = label(demo, task, lead_time_s=2.5)
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["kind"] == "label" and body["lead_time_s"] == 2.5
    assert body["left"]["side"] == "left" and body["right"]["side"] == "right"
    second = nxt(demo)
    assert second["task"]["image"]["id"] == ids[1]
    assert second["progress"]["labelled"] == 1 and second["progress"]["remaining"] == 1
    assert label(demo, second["task"]).status_code == 201
    done = nxt(demo)
    assert done["task"] is None and done["progress"]["remaining"] == 0


def test_an_image_is_leased_to_one_annotator(as_role: dict[str, httpx.Client]) -> None:
    ids = seed(as_role["supervisor"], 2)
    a = nxt(as_role["demonstrator"])["task"]
    b = nxt(as_role["demonstrator2"])["task"]
    assert {a["image"]["id"], b["image"]["id"]} == set(ids)
    # Nothing left for a third labeller while both leases are live.
    assert nxt(as_role["supervisor"])["task"] is None
    # Asking again renews the lease you hold instead of taking another image.
    again = nxt(as_role["demonstrator"])["task"]
    assert again["lease_token"] == a["lease_token"]


def test_prefetch_excludes_the_image_on_screen(as_role: dict[str, httpx.Client]) -> None:
    ids = seed(as_role["supervisor"], 3)
    demo = as_role["demonstrator"]
    shown = nxt(demo)["task"]
    ahead = nxt(demo, exclude=[shown["image"]["id"]])["task"]
    assert ahead["image"]["id"] != shown["image"]["id"] and ahead["image"]["id"] in ids
    assert label(demo, shown).status_code == 201
    # After the submit the prefetched lease is still ours and comes back first.
    assert nxt(demo, exclude=[])["task"]["image"]["id"] == ahead["image"]["id"]


def test_expired_lease_frees_the_image(as_role: dict[str, httpx.Client], db: Database) -> None:
    seed(as_role["supervisor"], 1)
    task = nxt(as_role["demonstrator"])["task"]
    with db.session(write=True) as s:
        s.execute(update(Image).values(lease_expires_at=dt.datetime(2000, 1, 1)))
    r = label(as_role["demonstrator"], task)
    assert r.status_code == 409 and "expired" in r.json()["detail"]
    assert annotation_count(db) == 0
    other = nxt(as_role["demonstrator2"])["task"]
    assert other["image"]["id"] == task["image"]["id"]
    assert label(as_role["demonstrator2"], other).status_code == 201


def test_bad_points_are_422_and_write_nothing(as_role: dict[str, httpx.Client],
                                              db: Database) -> None:
    seed(as_role["supervisor"], 2)
    demo = as_role["demonstrator"]
    task = nxt(demo)["task"]
    other = nxt(as_role["demonstrator2"])["task"]
    cands = task["image"]["candidates"]
    lefts = [c["id"] for c in cands if c["side"] == "left"]
    rights = [c["id"] for c in cands if c["side"] == "right"]
    foreign = other["image"]["candidates"][0]["id"]
    token = task["lease_token"]
    cases = [
        ((lefts[0], lefts[1]), "the right point must be a right candidate"),
        ((rights[0], rights[1]), "the left point must be a left candidate"),
        ((rights[0], lefts[0]), "the left point must be a left candidate"),
        ((lefts[0], foreign), f"candidate {foreign} is not a candidate of image"),
        ((lefts[0], 10**9), "is not a candidate of image"),
    ]
    for (left, right), message in cases:
        r = demo.post("/api/annotation/submit", json={
            "lease_token": token, "left_candidate_id": left, "right_candidate_id": right})
        assert r.status_code == 422, r.text
        assert message in r.json()["detail"]
    r = demo.post("/api/annotation/submit", json={"lease_token": token, "left_candidate_id": "x"})
    assert r.status_code == 422 and "left_candidate_id" in r.json()["detail"]
    assert annotation_count(db) == 0
    # The lease survives the refusals: a correct label still goes through.
    assert label(demo, task).status_code == 201


def test_stale_and_foreign_leases_are_409(as_role: dict[str, httpx.Client], db: Database) -> None:
    seed(as_role["supervisor"], 2)
    task = nxt(as_role["demonstrator"])["task"]
    r = label(as_role["demonstrator2"], task)
    assert r.status_code == 409 and "leased to another annotator" in r.json()["detail"]
    assert label(as_role["demonstrator"], task).status_code == 201
    r = label(as_role["demonstrator"], task)  # the same lease twice
    assert r.status_code == 409 and "no longer valid" in r.json()["detail"]
    assert annotation_count(db) == 1


def test_skip_needs_a_reason(as_role: dict[str, httpx.Client], db: Database) -> None:
    seed(as_role["supervisor"], 2)
    demo = as_role["demonstrator"]
    task = nxt(demo)["task"]
    r = demo.post("/api/annotation/skip", json={"lease_token": task["lease_token"], "reason": " "})
    assert r.status_code == 422 and "reason" in r.json()["detail"]
    assert annotation_count(db) == 0
    r = demo.post("/api/annotation/skip",
                  json={"lease_token": task["lease_token"], "reason": "folded over"})
    assert r.status_code == 201 and r.json()["skip_reason"] == "folded over"
    progress = nxt(demo)["progress"]
    assert progress["skipped"] == 1 and progress["remaining"] == 1
    # A skip by one person leaves the image open to others.
    assert nxt(as_role["demonstrator2"])["task"]["image"]["id"] == task["image"]["id"]


def test_undo_brings_the_image_back(as_role: dict[str, httpx.Client], db: Database) -> None:
    seed(as_role["supervisor"], 2)
    demo = as_role["demonstrator"]
    r = demo.post("/api/annotation/undo")
    assert r.status_code == 409 and "nothing to undo" in r.json()["detail"]
    task = nxt(demo)["task"]
    made = label(demo, task).json()
    r = demo.post("/api/annotation/undo")
    assert r.status_code == 200
    body = r.json()
    assert body["undone"]["id"] == made["id"] and body["undone"]["undone_at"]
    assert body["task"]["image"]["id"] == task["image"]["id"]
    assert nxt(demo)["progress"]["labelled"] == 0
    assert label(demo, body["task"]).status_code == 201
    with db.session() as s:
        kinds = [(a.undone_at is None)
                 for a in s.scalars(select(Annotation).order_by(Annotation.id))]
    assert kinds == [False, True]


def test_k_labels_per_image(settings: Settings, keys) -> None:  # type: ignore[no-untyped-def]
    k2 = settings.model_copy(update={"labels_per_image": 2})
    with running_server(k2) as base, client(base, keys.supervisor) as sup, \
            client(base, keys.demonstrator) as d1, client(base, keys.demonstrator2) as d2:
        seed(sup, 1)
        assert label(d1, nxt(d1)["task"]).status_code == 201
        assert nxt(d1)["task"] is None  # nobody labels the same image twice
        assert label(d2, nxt(d2)["task"]).status_code == 201
        assert nxt(sup)["task"] is None  # two labels: done
        assert nxt(sup)["progress"]["remaining"] == 0


def test_listing_and_review(as_role: dict[str, httpx.Client]) -> None:
    seed(as_role["supervisor"], 2)
    d1, d2, sup = as_role["demonstrator"], as_role["demonstrator2"], as_role["supervisor"]
    a = label(d1, nxt(d1)["task"]).json()
    label(d2, nxt(d2)["task"])
    mine = d1.get("/api/annotations").json()
    assert mine["count"] == 1 and mine["data"][0]["id"] == a["id"]
    # A demonstrator cannot look at someone else's annotations by asking.
    assert d1.get("/api/annotations", params={"annotator_id": 9999}).json()["count"] == 1
    assert sup.get("/api/annotations").json()["count"] == 2
    r = d1.post(f"/api/annotations/{a['id']}/review", json={"verdict": "rejected"})
    assert r.status_code == 403
    r = sup.post(f"/api/annotations/{a['id']}/review", json={"verdict": "rejected", "note": "off"})
    assert r.status_code == 200 and r.json()["review"] == "rejected"
    assert sup.get("/api/annotations", params={"review": "rejected"}).json()["count"] == 1
    r = sup.post("/api/annotations/424242/review", json={"verdict": "accepted"})
    assert r.status_code == 404
    r = sup.post(f"/api/annotations/{a['id']}/review", json={"verdict": "maybe"})
    assert r.status_code == 422 and "verdict" in r.json()["detail"]


@pytest.mark.parametrize("payload", [{"exclude": "x"}, {"exclude": list(range(100))}])
def test_next_rejects_bad_bodies(as_role: dict[str, httpx.Client], payload: dict) -> None:
    r = as_role["demonstrator"].post("/api/annotation/next", json=payload)
    assert r.status_code == 422 and "exclude" in r.json()["detail"]


def test_timestamps_carry_their_utc_offset(as_role: dict[str, httpx.Client]) -> None:
    seed(as_role["supervisor"], 1)
    task = nxt(as_role["demonstrator"])["task"]
    expires = dt.datetime.fromisoformat(task["lease_expires_at"])
    assert expires.utcoffset() == dt.timedelta(0)
    assert expires > dt.datetime.now(dt.UTC)
