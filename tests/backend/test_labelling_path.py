"""What a labelling request costs: the write transaction holds the lease (next) or the label
(submit) alone, the answer is read after it, and a cached key needs no thread or query."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from sqlalchemy import event

import backend.api.deps as deps
from backend.main import create_app
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.session import Database
from flatcell.ingest import ingest
from flatcell.storage import Store
from tests.helpers import fabric_png


class Statements:
    """Each SQL statement the app runs, and whether a write transaction ran it."""

    def __init__(self, db: Database) -> None:
        self.seen: list[tuple[bool, str]] = []
        event.listen(db.engine, "before_cursor_execute", self._on)

    def _on(self, conn: Any, _cursor: Any, statement: str, *_: Any) -> None:
        self.seen.append((bool(conn.get_execution_options().get("flatcell_write")),
                          " ".join(statement.split()).lower()))

    def take(self) -> tuple[list[str], list[str]]:
        writes = [s for w, s in self.seen if w]
        reads = [s for w, s in self.seen if not w]
        self.seen.clear()
        return writes, reads


class Client:
    """The app in this process (no server): each call one request through every middleware."""

    def __init__(self, app: FastAPI, key: str) -> None:
        self.app, self.key = app, key

    def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        async def go() -> httpx.Response:
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=self.app),
                                         base_url="http://test",
                                         headers={"X-API-Key": self.key}) as c:
                return await c.request(method, path, **kw)
        return asyncio.run(go())

    def post(self, path: str, **kw: Any) -> httpx.Response:
        return self.request("POST", path, **kw)


@pytest.fixture
def app_client(settings: Settings, db: Database) -> Iterator[tuple[Client, str, Statements]]:
    with db.session(write=True) as s:
        for i in range(3):
            ingest(s, Store(settings.data_dir), fabric_png(300 + i), settings, source="upload")
        key = create_key(s, "dee", "demonstrator")[1]
    app = create_app(settings)
    c = Client(app, key)
    assert c.request("GET", "/api/auth/me").status_code == 200  # the key cached, its use noted
    yield c, key, Statements(app.state.db)
    app.state.db.dispose()


def test_next_leases_in_the_write_transaction_and_reads_the_rest_after_it(
        app_client: tuple[Client, str, Statements]) -> None:
    c, _, statements = app_client
    r = c.post("/api/annotation/next", json={"exclude": []})
    assert r.status_code == 200 and r.json()["task"]["image"]["candidates"]
    assert r.json()["progress"]["remaining"] == 3
    writes, reads = statements.take()
    assert writes and any(s.startswith("update images set lease_token") for s in writes)
    # The candidates and the progress counts are no write's work: not under the write lock.
    assert not any("from candidates" in s or "count(" in s for s in writes), writes
    assert any("from candidates" in s for s in reads)
    assert len([s for s in reads if "count(" in s]) == 1  # the progress: one statement
    assert not any("api_keys" in s for s in writes + reads)  # the key came from the cache


def test_submit_answers_from_the_rows_it_wrote(
        app_client: tuple[Client, str, Statements]) -> None:
    c, _, statements = app_client
    task = c.post("/api/annotation/next", json={"exclude": []}).json()["task"]
    cands = task["image"]["candidates"]
    left = next(x["id"] for x in cands if x["side"] == "left")
    right = next(x["id"] for x in cands if x["side"] == "right")
    statements.take()
    r = c.post("/api/annotation/submit", json={"lease_token": task["lease_token"],
                                               "left_candidate_id": left,
                                               "right_candidate_id": right})
    assert r.status_code == 201, r.text
    body = r.json()
    assert (body["left"]["id"], body["right"]["id"]) == (left, right)
    assert body["execution_url"] is None  # an uploaded image is not executed
    writes, reads = statements.take()
    assert any(s.startswith("insert into annotations") for s in writes)
    # The lease released and the label counted in one statement.
    assert [s for s in writes if s.startswith("update images")] == [
        next(s for s in writes if "human_labels=(images.human_labels + ?)" in s)]
    # Its points were loaded to check them; its execution is known: no query to answer.
    assert not any("label_executions" in s for s in writes + reads), writes + reads
    assert reads == []


def test_a_cached_key_is_checked_on_the_event_loop(
        app_client: tuple[Client, str, Statements], monkeypatch: pytest.MonkeyPatch) -> None:
    c, key, statements = app_client
    hops: list[object] = []
    real = deps.run_in_threadpool

    async def counted(fn: Any, *args: Any) -> Any:
        hops.append(fn)
        return await real(fn, *args)

    monkeypatch.setattr(deps, "run_in_threadpool", counted)
    assert c.post("/api/annotation/next", json={"exclude": []}).status_code == 200
    assert hops == []  # the body limit's key check and the route's, both from the cache
    c.app.state.key_cache.clear()
    statements.take()
    assert c.post("/api/annotation/next", json={"exclude": []}).status_code == 200
    assert hops and all(h is deps.resolve_key_cached for h in hops)
    # A refresh reads the key and its owner in one statement.
    keys = [s for s in statements.take()[1] if "from api_keys" in s]
    assert len(keys) == 1 and "annotators" in keys[0]
    # A key never seen is looked up (in a thread) and refused before the body is read.
    r = c.post("/api/annotation/next", json={"exclude": []},
               headers={"X-API-Key": key[:-2] + "xx"})
    assert r.status_code == 401
