"""The 3-D viewer behind the API: supervisors only, HTTP and websocket proxied to the worker's
viser server, the websocket only from this origin and closed once its key is revoked; replay
requests; the dashboard's job event stream."""

from __future__ import annotations

import datetime as dt
import json
import os
import time
from collections.abc import Iterator

import httpx
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect
from websockets.typing import Origin

from backend.api.routes.viewer import origin_problem
from backend.api.security import policy_for
from bench.server import free_port
from flatcell.auth import create_key, revoke_key
from flatcell.db.models import Job, Step, Trial, WorkerRow, utcnow
from flatcell.db.session import Database

os.environ.setdefault("MUJOCO_GL", "egl")
from sim.viewer import VISER_PROTOCOL, CellViewer


@pytest.fixture(scope="module")
def cell_viewer() -> Iterator[CellViewer]:
    v = CellViewer(port=free_port())
    yield v
    v.close()


@pytest.fixture
def worker(db: Database, cell_viewer: CellViewer) -> str:
    with db.session(write=True) as s:
        s.add(WorkerRow(id="w-live", host="test", pid=os.getpid(),
                        viewer_url=f"http://127.0.0.1:{cell_viewer.port}"))
        s.add(WorkerRow(id="w-blind", host="test", pid=1, viewer_url=None))
        s.add(WorkerRow(id="w-dead", host="test", pid=2, viewer_url="http://127.0.0.1:9",
                        heartbeat_at=utcnow() - dt.timedelta(minutes=5)))
    return "w-live"


def test_the_viewer_page_needs_a_supervisor_key(as_role: dict[str, httpx.Client],
                                                worker: str) -> None:
    path = f"/viewer/{worker}/"
    r = as_role["anonymous"].get(path)
    assert r.status_code == 401 and "supervisor key" in r.json()["detail"]
    r = as_role["demonstrator"].get(path)
    assert r.status_code == 403 and "for supervisors" in r.json()["detail"]
    assert as_role["client"].get(path).status_code == 403
    r = as_role["supervisor"].get(path)
    assert r.status_code == 200 and "<title>Viser</title>" in r.text


def test_the_proxied_viewer_page_has_the_viewer_policy(as_role: dict[str, httpx.Client],
                                                       server: str, worker: str) -> None:
    r = as_role["supervisor"].get(f"/viewer/{worker}/")
    assert r.status_code == 200
    assert r.headers["x-frame-options"] == "SAMEORIGIN"
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["referrer-policy"] == "no-referrer"
    host = server.removeprefix("http://")
    assert r.headers["content-security-policy"] == policy_for(f"/viewer/{worker}/", host)
    assert f"ws://{host}" in r.headers["content-security-policy"]


def test_the_session_cookie_lets_an_iframe_in(server: str, keys, worker: str) -> None:  # type: ignore[no-untyped-def]
    with httpx.Client(base_url=server) as browser:
        assert browser.post("/api/viewer/session").status_code == 401
        r = browser.post("/api/viewer/session", headers={"X-API-Key": keys.demonstrator})
        assert r.status_code == 403
        r = browser.post("/api/viewer/session", headers={"X-API-Key": keys.supervisor})
        assert r.status_code == 204
        cookie = r.headers["set-cookie"].lower()
        assert "httponly" in cookie and "samesite=strict" in cookie and "path=/viewer" in cookie
        assert browser.get(f"/viewer/{worker}/").status_code == 200  # the cookie alone
        browser.delete("/api/viewer/session")
        assert browser.get(f"/viewer/{worker}/").status_code == 401


def test_unknown_dead_and_blind_workers(as_role: dict[str, httpx.Client], worker: str) -> None:
    sup = as_role["supervisor"]
    assert sup.get("/viewer/nobody/").status_code == 404
    r = sup.get("/viewer/w-dead/")
    assert r.status_code == 404 and "not running" in r.json()["detail"]
    r = sup.get("/viewer/w-blind/")
    assert r.status_code == 409 and "no 3-D viewer" in r.json()["detail"]
    workers = {w["id"]: w for w in sup.get("/api/workers").json()["data"]}
    assert workers["w-live"]["alive"] and workers["w-live"]["viewer_path"] == "/viewer/w-live/"
    assert not workers["w-dead"]["alive"]
    assert workers["w-blind"]["viewer_path"] is None


def test_the_websocket_is_proxied_for_supervisors_only(server: str, keys, worker: str) -> None:  # type: ignore[no-untyped-def]
    url = server.replace("http", "ws") + f"/viewer/{worker}"
    for key, code, text in ((None, 401, "needs a supervisor key"),
                            (keys.demonstrator, 403, "for supervisors")):
        headers = {"X-API-Key": key} if key else {}
        with pytest.raises(InvalidStatus) as err:
            connect(url, additional_headers=headers, subprotocols=[VISER_PROTOCOL],
                    open_timeout=5).close()
        assert err.value.response.status_code == code
        assert text in json.loads(err.value.response.body)["detail"]
    with connect(url, additional_headers={"X-API-Key": keys.supervisor},
                 subprotocols=[VISER_PROTOCOL], open_timeout=5, max_size=None) as ws:
        assert ws.subprotocol == VISER_PROTOCOL
        received = 0
        while received < 10_000:  # the scene's backlog, binary windows: the cell's meshes
            msg = ws.recv(timeout=5)
            assert isinstance(msg, bytes)
            received += len(msg)


def test_the_websocket_refuses_other_origins(server: str, keys, worker: str) -> None:  # type: ignore[no-untyped-def]
    url = server.replace("http", "ws") + f"/viewer/{worker}"
    auth = {"X-API-Key": keys.supervisor}
    for origin in ("http://evil.example", "http://127.0.0.1:1", "null", "file://",
                   server.replace("127.0.0.1", "localhost")):
        with pytest.raises(InvalidStatus) as err:
            connect(url, origin=Origin(origin), additional_headers=auth,
                    subprotocols=[VISER_PROTOCOL], open_timeout=5).close()
        assert err.value.response.status_code == 403, origin
        assert "Origin" in json.loads(err.value.response.body)["detail"], origin
    # This server's own origin (what the dashboard's iframe sends) is let in.
    with connect(url, origin=Origin(server), additional_headers=auth,
                 subprotocols=[VISER_PROTOCOL], open_timeout=5, max_size=None) as ws:
        assert isinstance(ws.recv(timeout=5), bytes)


@pytest.mark.parametrize(
    ("origin", "host", "ok"),
    [(None, "lab:8000", True), ("http://lab:8000", "lab:8000", True),
     ("https://Lab.example", "lab.example:443", True), ("http://lab", "lab:80", True),
     ("https://lab", "lab:80", False), ("http://lab:8001", "lab:8000", False),
     ("http://lab:8000", None, False), ("ws://lab:8000", "lab:8000", False)])
def test_origin_rule(origin: str | None, host: str | None, ok: bool) -> None:
    assert (origin_problem(origin, host) is None) == ok


@pytest.mark.parametrize("how", ["api", "database"])
def test_the_websocket_closes_when_its_key_is_revoked(  # type: ignore[no-untyped-def]
        server: str, keys, db: Database, worker: str, how: str) -> None:
    with db.session(write=True) as s:
        key = create_key(s, "night-shift", "supervisor")[1]
    url = server.replace("http", "ws") + f"/viewer/{worker}"
    with connect(url, additional_headers={"X-API-Key": key}, subprotocols=[VISER_PROTOCOL],
                 open_timeout=5, max_size=None) as ws:
        assert isinstance(ws.recv(timeout=5), bytes)
        prefix = key.split("_")[1]
        if how == "api":
            with httpx.Client(base_url=server, headers={"X-API-Key": keys.admin}) as admin:
                assert admin.post(f"/api/admin/keys/{prefix}/revoke").status_code == 204
        else:  # `flatcell keys revoke` from another process: this one's key cache is stale
            with db.session(write=True) as s:
                revoke_key(s, prefix)
        revoked = time.monotonic()
        with pytest.raises(ConnectionClosed) as closed:
            while time.monotonic() - revoked < 15:
                ws.recv(timeout=15)
        waited = time.monotonic() - revoked
    assert closed.value.rcvd is not None
    assert closed.value.rcvd.code == 1008 and closed.value.rcvd.reason == "API key revoked"
    assert waited < 6, waited  # re-checked every 2 s


def _trial_with_steps(db: Database, *, recorded: bool) -> int:
    with db.session(write=True) as s:
        job = Job(kind="flatten", params={}, request_hash="x")
        s.add(job)
        s.flush()
        trial = Trial(job_id=job.id, index=0, policy="random", policy_version="1", fabric="I",
                      tier="buckles", seed=1, initial_coverage=0.7)
        s.add(trial)
        s.flush()
        s.add(Step(trial_id=trial.id, index=0, status="ok", before_sha="0" * 64,
                   coverage_before=0.7, action_px=[1, 2, 3, 4],
                   replay_file="replays/x.npz" if recorded else None))
        return trial.id


def test_replay_requests(as_role: dict[str, httpx.Client], db: Database, worker: str) -> None:
    sup = as_role["supervisor"]
    recorded, bare = _trial_with_steps(db, recorded=True), _trial_with_steps(db, recorded=False)
    url = f"/api/workers/{worker}/replay"
    assert as_role["demonstrator"].post(url, json={"trial_id": recorded}).status_code == 403
    r = sup.post(url, json={"trial_id": recorded, "step_index": 0})
    assert r.status_code == 202 and r.json()["steps"] == 1
    sup.post(url, json={"trial_id": recorded})
    with db.session() as s:
        row = s.get(WorkerRow, worker)
        assert (row.replay_trial_id, row.replay_step_index, row.replay_seq) == (recorded, None, 2)
    cases = [({"trial_id": bare}, 422, "no 3-D record"),
             ({"trial_id": 999}, 404, "trial 999 does not exist"),
             ({"trial_id": recorded, "step_index": 5}, 404, "has no step 5"),
             ({"trial_id": recorded, "step_index": -1}, 422, "step_index"),
             ({"trial": recorded}, 422, "trial_id")]
    for body, code, text in cases:
        r = sup.post(url, json=body)
        assert r.status_code == code and text in r.json()["detail"], (body, r.text)
    assert sup.post("/api/workers/w-blind/replay", json={"trial_id": recorded}).status_code == 409
    assert sup.post("/api/workers/w-dead/replay", json={"trial_id": recorded}).status_code == 404
    with db.session() as s:  # the refused requests changed nothing
        assert s.get(WorkerRow, worker).replay_seq == 2


def test_the_event_stream_reports_new_jobs_and_progress(as_role: dict[str, httpx.Client],
                                                        db: Database) -> None:
    sup = as_role["supervisor"]
    assert as_role["demonstrator"].get("/api/events").status_code == 403
    r = sup.post("/api/jobs", json={"kind": "flatten",
                                    "params": {"policy": "wrinkle", "trials": 2}})
    assert r.status_code == 202, r.text
    first = r.json()
    seen: list[dict] = []
    with sup.stream("GET", "/api/events", timeout=20) as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if not line.startswith("data:"):
                continue
            seen.append(json.loads(line[5:]))
            if len(seen) == 1:
                assert seen[0]["id"] == first["id"] and seen[0]["progress_done"] == 0
                with db.session(write=True) as s:  # a worker's progress, as it writes it
                    s.get(Job, first["id"]).progress_done = 1
                second = sup.post("/api/jobs", json={"kind": "generate",
                                                     "params": {"count": 1}}).json()
            if len(seen) == 3:
                break
    by_id = {(e["id"], e["progress_done"]) for e in seen}
    assert (first["id"], 1) in by_id and (second["id"], 0) in by_id
