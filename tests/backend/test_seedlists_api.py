"""Seed lists over REST: supervisors and admins add them, job clients read them; a refused
body stores nothing."""

from __future__ import annotations

import httpx
import pytest
from sqlalchemy import select

from flatcell.db.models import SeedList
from flatcell.db.session import Database


def stored(db: Database) -> list[str]:
    with db.session() as s:
        return list(s.scalars(select(SeedList.name).order_by(SeedList.name)))


def test_create_then_read(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["supervisor"].post("/api/seed-lists", json={"name": "mine", "seeds": [7, 3, 9]})
    assert r.status_code == 201, r.text
    assert r.json() == {"name": "mine", "seeds": [7, 3, 9], "count": 3}
    assert r.headers["location"] == "/api/seed-lists/mine"
    assert as_role["admin"].post("/api/seed-lists",
                                 json={"name": "theirs", "seeds": [1]}).status_code == 201

    listed = as_role["client"].get("/api/seed-lists").json()
    assert listed == {"count": 3, "data": [{"name": "mine", "count": 3},
                                           {"name": "table2", "count": 50},
                                           {"name": "theirs", "count": 1}]}
    one = as_role["client"].get("/api/seed-lists/mine")
    assert one.status_code == 200 and one.json()["seeds"] == [7, 3, 9]
    table2 = as_role["supervisor"].get("/api/seed-lists/table2").json()
    assert table2["seeds"] == list(range(5000, 5050)) and table2["count"] == 50
    missing = as_role["admin"].get("/api/seed-lists/nope")
    assert missing.status_code == 404 and "no seed list named 'nope'" in missing.json()["detail"]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ({"name": "s", "seeds": ["a"]}, "seeds.0: Input should be a valid integer"),
        ({"name": "s", "seeds": [5.5]}, "seeds.0: Input should be a valid integer"),
        ({"name": "s", "seeds": ["5"]}, "seeds.0: Input should be a valid integer"),
        ({"name": "s", "seeds": [5.0]}, "seeds.0: Input should be a valid integer"),
        ({"name": "s", "seeds": [1, True]}, "seeds.1: Input should be a valid integer"),
        ({"name": "s", "seeds": []}, "at least one seed"),
        ({"name": "s", "seeds": [4, 8, 4]}, "seeds[2]: seed 4 is listed twice"),
        ({"name": "s", "seeds": [-1]}, "seed -1 is negative"),
        ({"name": "s", "seeds": [2**31]}, "too large"),
        ({"name": "a/b", "seeds": [1]}, "seed list name 'a/b'"),
        ({"name": "", "seeds": [1]}, "seed list name ''"),
        ({"name": 5, "seeds": [1]}, "name: Input should be a valid string"),
        ({"name": "s", "seeds": [1], "extra": 1}, "extra"),
        ({"seeds": [1]}, "name: Field required"),
    ],
)
def test_bad_bodies_are_422_and_store_nothing(as_role: dict[str, httpx.Client], db: Database,
                                              body: dict, message: str) -> None:
    r = as_role["supervisor"].post("/api/seed-lists", json=body)
    assert r.status_code == 422, r.text
    assert message in r.json()["detail"]
    assert stored(db) == ["table2"]


def test_a_taken_name_is_409(as_role: dict[str, httpx.Client]) -> None:
    sup = as_role["supervisor"]
    assert sup.post("/api/seed-lists", json={"name": "mine", "seeds": [1, 2]}).status_code == 201
    r = sup.post("/api/seed-lists", json={"name": "mine", "seeds": [3]})
    assert r.status_code == 409 and "'mine' already exists" in r.json()["detail"]
    assert sup.post("/api/seed-lists", json={"name": "table2", "seeds": [3]}).status_code == 409
    assert sup.get("/api/seed-lists/mine").json()["seeds"] == [1, 2]


def test_roles(as_role: dict[str, httpx.Client], db: Database) -> None:
    body = {"name": "mine", "seeds": [1]}
    for role in ("demonstrator", "client"):
        r = as_role[role].post("/api/seed-lists", json=body)
        assert r.status_code == 403 and "supervisor or admin" in r.json()["detail"]
    assert as_role["demonstrator"].get("/api/seed-lists").status_code == 403
    assert as_role["demonstrator"].get("/api/seed-lists/table2").status_code == 403
    assert as_role["anonymous"].get("/api/seed-lists").status_code == 401
    assert as_role["anonymous"].post("/api/seed-lists", json=body).status_code == 401
    assert stored(db) == ["table2"]


def test_an_evaluate_job_on_an_unknown_list_is_refused(as_role: dict[str, httpx.Client]) -> None:
    body = {"kind": "evaluate", "params": {"policies": ["random"], "seed_list": "nope"}}
    r = as_role["client"].post("/api/jobs", json=body)
    assert r.status_code == 422 and "unknown seed list 'nope'" in r.json()["detail"]
    assert as_role["client"].get("/api/jobs").json()["count"] == 0
