"""End to end: the API starts, a client posts an evaluate job, a worker runs it, the client
follows the event stream to the end and reads the Table 2 rows."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest

from flatcell.config import Settings
from tests.helpers import PATIENCE_S
from tests.worker.helpers import start_worker, stop

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(300)]


def read_events(client: httpx.Client, url: str) -> list[tuple[str, dict]]:
    events: list[tuple[str, dict]] = []
    name = None
    with client.stream("GET", url, timeout=240) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and name:
                events.append((name, json.loads(line.split(":", 1)[1])))
                if name == "end":
                    break
    return events


def test_evaluate_random_and_wrinkle_on_two_seeds(server: str, keys, settings: Settings,  # type: ignore[no-untyped-def]
                                                     tmp_path: Path) -> None:
    worker = start_worker(settings, log=tmp_path / "worker.log", viewer=False)
    try:
        with httpx.Client(base_url=server, headers={"X-API-Key": keys.client},
                          timeout=PATIENCE_S) as c:
            body = {"kind": "evaluate", "params": {"policies": ["random", "wrinkle"],
                                                   "seeds": 2, "max_ops": 1}}
            r = c.post("/api/jobs", json=body, headers={"Idempotency-Key": "e2e-eval"})
            assert r.status_code == 202
            events = read_events(c, r.headers["location"] + "/events")
            rows = c.get("/api/evaluations", params={"job_id": r.json()["id"]}).json()
            trials = c.get(r.headers["location"] + "/trials").json()
            step = next(e for n, e in events if n == "step")
            png = c.get(step["before_url"])
    finally:
        stop(worker)
    kinds = [n for n, _ in events]
    assert kinds[-1] == "end" and events[-1][1]["status"] == "succeeded", \
        (tmp_path / "worker.log").read_text()[-3000:]
    progress = [e["done"] for n, e in events if n == "progress"]
    assert progress == sorted(progress) and progress[-1] == 4  # 2 policies × 2 seeds
    assert kinds.count("step") == sum(t["operations"] for t in trials["data"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert trials["count"] == 4
    by_policy = {row["policy"]: row for row in rows["data"]}
    assert set(by_policy) == {"random", "wrinkle"}
    for row in by_policy.values():
        assert row["trials"] == 2 and row["fabric"] == "I" and row["seed_list"] == "table2"
        assert 0.0 <= row["one_op_success_rate"] <= row["final_success_rate"] <= 1.0
        assert row["min_operations"] == row["mean_operations"] == row["max_operations"] == 1
    # Paired: both policies saw the same two starts.
    seeds = {p: sorted(t["seed"] for t in trials["data"] if t["policy"] == p) for p in by_policy}
    assert seeds["random"] == seeds["wrinkle"] == [5000, 5001]
