"""Table 2 and Figure 14 over REST, pooled by the server from evaluation rows stored in a real
SQLite database: the figures are those of the pooled trials (checked against hand-computed
ones), the latest row of each policy, fabric and tier counts, the filters narrow the rows."""

from __future__ import annotations

import datetime as dt
import math

import httpx
import pytest

from flatcell.db.models import EvaluationRow, Job, JobStatus
from flatcell.db.session import Database

T0 = dt.datetime(2025, 1, 1)


def store_rows(db: Database, groups: list[tuple[int, int, str, str, str, list[int], list[bool]]]
               ) -> None:
    """(job, day, policy, fabric, tier, operations per trial, success per trial) → one stored
    row each, its figures computed here the way the worker stores them (population std)."""
    with db.session(write=True) as s:
        for job_id in sorted({g[0] for g in groups}):
            s.add(Job(id=job_id, kind="evaluate", params={}, request_hash=f"h{job_id}",
                      status=JobStatus.succeeded))
        s.flush()
        for job_id, day, policy, fabric, tier, ops, ok in groups:
            n = len(ops)
            mean = sum(ops) / n
            s.add(EvaluationRow(
                job_id=job_id, policy=policy, policy_version="1", fabric=fabric, tier=tier,
                seed_list="table2", trials=n, final_success_rate=sum(ok) / n,
                one_op_success_rate=sum(k and o == 1 for o, k in zip(ops, ok, strict=True)) / n,
                mean_operations=mean,
                std_operations=math.sqrt(sum((o - mean) ** 2 for o in ops) / n),
                min_operations=min(ops), max_operations=max(ops), max_ops=10,
                created_at=T0 + dt.timedelta(days=day)))


# random on I/buckles twice (job 3's, later, replaces job 1's), on II/buckles and on I/corner;
# wrinkle on I and IV. The groups differ in size, so an average of averages would show.
ROWS = [
    (1, 0, "random", "I", "buckles", [1, 2, 3, 2], [True, True, False, True]),
    (2, 1, "random", "II", "buckles", [5, 7, 6, 6, 8, 4], [False, True, False, False, True, False]),
    (2, 1, "wrinkle", "I", "buckles", [1, 1, 2], [True, True, True]),
    (2, 1, "wrinkle", "IV", "buckles", [3, 5], [True, False]),
    (3, 2, "random", "I", "buckles", [1, 1, 4], [True, False, True]),
    (4, 3, "random", "I", "corner", [2, 3], [True, True]),
]


@pytest.fixture
def stored(db: Database) -> None:
    store_rows(db, ROWS)


def test_table2_pools_the_latest_rows_over_their_trials(
        stored: None, as_role: dict[str, httpx.Client]) -> None:
    r = as_role["client"].get("/api/evaluations/table2")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == 2 and [row["policy"] for row in body["data"]] == ["random", "wrinkle"]
    rnd, wr = body["data"]
    # random: job 3's I/buckles [1,1,4] (job 1's is older), job 2's II/buckles [5,7,6,6,8,4],
    # job 4's I/corner [2,3]: 11 trials, Σops = 47, Σops² = 257, 6 successes, 1 in one op.
    assert rnd["trials"] == 11 and rnd["rows"] == 3
    assert rnd["final_success_rate"] == pytest.approx(6 / 11)
    assert rnd["one_op_success_rate"] == pytest.approx(1 / 11)
    assert rnd["mean_operations"] == pytest.approx(47 / 11)
    assert rnd["std_operations"] == pytest.approx(math.sqrt(257 / 11 - (47 / 11) ** 2))
    assert rnd["std_operations"] == pytest.approx(math.sqrt(618) / 11)
    assert (rnd["min_operations"], rnd["max_operations"]) == (1, 8)
    # Not the average of the three rows' means (2 + 6 + 2.5) / 3 = 3.5:
    assert rnd["mean_operations"] != pytest.approx(3.5)
    # wrinkle: [1,1,2] and [3,5]: 5 trials, mean 12/5, Σops² = 40, 4 successes, 2 in one op.
    assert wr["trials"] == 5 and wr["rows"] == 2
    assert wr["final_success_rate"] == pytest.approx(0.8)
    assert wr["one_op_success_rate"] == pytest.approx(0.4)
    assert wr["mean_operations"] == pytest.approx(2.4)
    assert wr["std_operations"] == pytest.approx(math.sqrt(40 / 5 - 2.4**2))
    assert (wr["min_operations"], wr["max_operations"]) == (1, 5)


def test_table2_filters_before_pooling(stored: None, as_role: dict[str, httpx.Client]) -> None:
    c = as_role["supervisor"]
    only_ii = c.get("/api/evaluations/table2", params={"fabric": "II"}).json()["data"]
    assert [(row["policy"], row["trials"]) for row in only_ii] == [("random", 6)]
    assert only_ii[0]["mean_operations"] == pytest.approx(6.0)
    assert only_ii[0]["std_operations"] == pytest.approx(math.sqrt(10 / 6))
    corner = c.get("/api/evaluations/table2", params={"tier": "corner"}).json()["data"]
    assert [(row["policy"], row["final_success_rate"]) for row in corner] == [("random", 1.0)]
    buckles_i = c.get("/api/evaluations/table2",
                      params={"policy": "random", "fabric": "I", "tier": "buckles"}).json()
    assert buckles_i["count"] == 1
    assert buckles_i["data"][0]["trials"] == 3  # the newest row alone, job 3's
    assert buckles_i["data"][0]["final_success_rate"] == pytest.approx(2 / 3)
    assert c.get("/api/evaluations/table2", params={"policy": "nobody"}).json() == {
        "data": [], "count": 0}


def test_a_tie_in_time_goes_to_the_later_job(db: Database,
                                             as_role: dict[str, httpx.Client]) -> None:
    store_rows(db, [(8, 0, "random", "I", "buckles", [3], [False]),
                    (7, 0, "random", "I", "buckles", [1, 1], [True, True])])
    (row,) = as_role["client"].get("/api/evaluations/table2").json()["data"]
    assert (row["trials"], row["final_success_rate"]) == (1, 0.0)


def test_by_fabric_is_figure_14(stored: None, as_role: dict[str, httpx.Client]) -> None:
    c = as_role["client"]
    body = c.get("/api/evaluations/by-fabric").json()
    assert body["fabrics"] == ["I", "II", "IV"]
    assert [row["policy"] for row in body["data"]] == ["random", "wrinkle"]
    rnd, wr = body["data"]
    assert set(rnd["cells"]) == {"I", "II"}  # random was not run on IV
    # random on I: both tiers pooled, [1,1,4] and [2,3]: 4 of 5 succeeded, mean 11/5.
    assert rnd["cells"]["I"]["trials"] == 5 and rnd["cells"]["I"]["rows"] == 2
    assert rnd["cells"]["I"]["final_success_rate"] == pytest.approx(0.8)
    assert rnd["cells"]["I"]["mean_operations"] == pytest.approx(2.2)
    assert rnd["cells"]["II"]["final_success_rate"] == pytest.approx(2 / 6)
    assert set(wr["cells"]) == {"I", "IV"}
    assert wr["cells"]["IV"]["final_success_rate"] == pytest.approx(0.5)
    narrowed = c.get("/api/evaluations/by-fabric", params={"fabric": "II"}).json()
    assert narrowed["fabrics"] == ["II"] and [r["policy"] for r in narrowed["data"]] == ["random"]


def test_filters_list_every_stored_value(stored: None, as_role: dict[str, httpx.Client]) -> None:
    assert as_role["client"].get("/api/evaluations/filters").json() == {
        "policy": ["random", "wrinkle"], "fabric": ["I", "II", "IV"],
        "tier": ["buckles", "corner"], "shape": ["square"], "stored_rows": 6}


def test_no_rows_no_tables(as_role: dict[str, httpx.Client]) -> None:
    c = as_role["client"]
    assert c.get("/api/evaluations/table2").json() == {"data": [], "count": 0}
    assert c.get("/api/evaluations/by-fabric").json() == {"fabrics": [], "data": [], "count": 0}
    assert c.get("/api/evaluations/filters").json() == {
        "policy": [], "fabric": [], "tier": [], "shape": [], "stored_rows": 0}


@pytest.mark.parametrize("path", ["/api/evaluations/table2", "/api/evaluations/by-fabric",
                                  "/api/evaluations/filters"])
def test_job_clients_only(as_role: dict[str, httpx.Client], path: str) -> None:
    assert as_role["demonstrator"].get(path).status_code == 403
    assert as_role["anonymous"].get(path).status_code == 401
    assert as_role["admin"].get(path).status_code == 200


def test_each_shape_is_its_own_latest_row_and_a_filter(db: Database,
                                                      as_role: dict[str, httpx.Client]) -> None:
    """A circle's row does not replace the square's: both count, and ?shape= picks one."""
    store_rows(db, [(1, 0, "random", "I", "buckles", [1, 1], [True, True]),
                    (2, 1, "random", "I", "buckles", [3], [False])])
    with db.session(write=True) as s:
        s.get(EvaluationRow, 2).shape = "circle"  # type: ignore[union-attr]
    c = as_role["client"]
    (row,) = c.get("/api/evaluations/table2").json()["data"]
    assert (row["trials"], row["rows"]) == (3, 2)
    (circle,) = c.get("/api/evaluations/table2", params={"shape": "circle"}).json()["data"]
    assert (circle["trials"], circle["final_success_rate"]) == (1, 0.0)
    assert c.get("/api/evaluations/filters").json()["shape"] == ["circle", "square"]
    assert c.get("/api/evaluations", params={"shape": "circle"}).json()["data"][0]["shape"] \
        == "circle"
