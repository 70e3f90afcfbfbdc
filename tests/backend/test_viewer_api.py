"""The 3-D viewer behind the API: supervisors only, HTTP and websocket proxied to the worker's
viser server, with a key (X-API-Key or Bearer) or a short-lived viewer token in the path (no
key in any cookie), sandboxed, the websocket only from this origin (or the sandboxed page's
"null" with a token) and closed once its key is revoked; replay requests; the dashboard's job
event stream."""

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

from backend.api.routes.viewer import WORKER_SHIM, origin_problem
from backend.api.security import policy_for
from backend.api.viewer_tokens import SECRET_FILE, TokenRefused, issue, load_secret, verify
from bench.server import free_port
from flatcell.auth import create_key, live_key, revoke_key
from flatcell.config import Settings
from flatcell.db.models import Job, Step, Trial, WorkerRow, utcnow
from flatcell.db.session import Database
from tests.helpers import PATIENCE_S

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
    # The sandboxed page's module worker runs as a classic one: the shim comes first.
    assert r.text.index(WORKER_SHIM) < r.text.index("<title>Viser</title>")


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


def token_for(server: str, key: str) -> str:
    r = httpx.post(server + "/api/viewer/session", headers={"X-API-Key": key},
                   timeout=PATIENCE_S)
    assert r.status_code == 200, r.text
    return r.json()["token"]


def test_a_viewer_token_lets_the_sandboxed_frame_in(server: str, keys, settings: Settings,  # type: ignore[no-untyped-def]
                                                    worker: str) -> None:
    with httpx.Client(base_url=server, timeout=PATIENCE_S) as browser:
        assert browser.post("/api/viewer/session").status_code == 401
        r = browser.post("/api/viewer/session", headers={"X-API-Key": keys.demonstrator})
        assert r.status_code == 403
        assert browser.post("/api/viewer/session",
                            headers={"X-API-Key": keys.client}).status_code == 403
        r = browser.post("/api/viewer/session", headers={"X-API-Key": keys.supervisor})
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["expires_in_s"] == settings.viewer_token_ttl_s == 600
        left = (dt.datetime.fromisoformat(body["expires_at"]) - dt.datetime.now(dt.UTC))
        assert 590 < left.total_seconds() <= 600
        # No key in any cookie: the only cookie header deletes the one older versions set.
        for cookie in r.headers.get_list("set-cookie"):
            assert keys.supervisor not in cookie and "max-age=0" in cookie.lower(), cookie
        token = body["token"]
        assert keys.supervisor not in token
        assert keys.supervisor.split("_", 2)[2] not in token  # the secret: it may hold "_"
        # The token alone (in the path: the sandboxed page sends no header and no cookie).
        r = browser.get(f"/viewer/{worker}/t/{token}/")
        assert r.status_code == 200 and "<title>Viser</title>" in r.text
        assert r.headers["content-security-policy"] == \
            policy_for(f"/viewer/{worker}/t/{token}/", server.removeprefix("http://"))
        r = browser.get(f"/viewer/{worker}/t/{token}", follow_redirects=False)
        assert r.status_code == 307 and r.headers["location"] == f"/viewer/{worker}/t/{token}/"
        # Bearer works like the API; the old cookie (a raw key) lets nobody in any more.
        assert browser.get(f"/viewer/{worker}/", headers={
            "Authorization": f"Bearer {keys.supervisor}"}).status_code == 200
        browser.cookies.set("flatcell_viewer", keys.supervisor, path="/viewer")
        r = browser.get(f"/viewer/{worker}/")
        assert r.status_code == 401 and "viewer token" in r.json()["detail"]
        assert browser.delete("/api/viewer/session").status_code == 204


def test_a_viewer_token_is_no_api_key(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    token = token_for(server, keys.admin)
    for headers in ({"X-API-Key": token}, {"Authorization": f"Bearer {token}"}):
        for path in ("/api/auth/me", "/api/workers", "/api/admin/keys"):
            r = httpx.get(server + path, headers=headers, timeout=PATIENCE_S)
            assert r.status_code == 401 and "API key" in r.json()["detail"], (path, r.text)
        r = httpx.post(server + "/api/viewer/session", headers=headers,  # nor gets more tokens
                       timeout=PATIENCE_S)
        assert r.status_code == 401


def test_bad_tokens_are_refused_with_their_reason(server: str, keys, db: Database,  # type: ignore[no-untyped-def]
                                                  settings: Settings, worker: str) -> None:
    token = token_for(server, keys.supervisor)  # the server made its secret
    secret = (settings.data_dir / SECRET_FILE).read_bytes().strip()
    with db.session() as s:
        sup = live_key(s, keys.supervisor)
        dee = live_key(s, keys.demonstrator)
        assert sup is not None and dee is not None
        expired, _ = issue(secret, sup, 600, now=time.time() - 601)
        demonstrators, _ = issue(secret, dee, 600)
        foreign, _ = issue(b"another server's secret, 32 bytes!", sup, 600)
    v, prefix, expires, sig = token.split(".")
    tampered = [f"{v}.{prefix}.{int(expires) + 3600}.{sig}",  # a longer life
                f"{v}.{dee.prefix}.{expires}.{sig}",  # another key
                f"{v}.{prefix}.{expires}.{sig[:-1]}{'A' if sig[-1] != 'A' else 'B'}"]
    cases = [(expired, 401, "expired"), (demonstrators, 403, "for supervisors"),
             (foreign, 401, "invalid viewer token"), ("fc_nope", 401, "malformed"),
             *((t, 401, "invalid viewer token") for t in tampered)]
    for bad, code, text in cases:
        r = httpx.get(f"{server}/viewer/{worker}/t/{bad}/", timeout=PATIENCE_S)
        assert r.status_code == code and text in r.json()["detail"], (bad, r.text)
        with pytest.raises(InvalidStatus) as err:
            connect(server.replace("http", "ws") + f"/viewer/{worker}/t/{bad}",
                    origin=Origin("null"), subprotocols=[VISER_PROTOCOL],
                    open_timeout=PATIENCE_S).close()
        assert err.value.response.status_code == code, bad
        assert text in json.loads(err.value.response.body)["detail"], bad
    assert httpx.get(f"{server}/viewer/{worker}/t/{token}/",
                     timeout=PATIENCE_S).status_code == 200


def test_revoking_the_key_revokes_its_tokens(server: str, keys, db: Database,  # type: ignore[no-untyped-def]
                                             worker: str) -> None:
    with db.session(write=True) as s:
        key = create_key(s, "late-shift", "supervisor")[1]
    token = token_for(server, key)
    assert httpx.get(f"{server}/viewer/{worker}/t/{token}/",
                     timeout=PATIENCE_S).status_code == 200
    with db.session(write=True) as s:  # `flatcell keys revoke`, past the API's key cache
        revoke_key(s, key.split("_")[1])
    r = httpx.get(f"{server}/viewer/{worker}/t/{token}/", timeout=PATIENCE_S)
    assert r.status_code == 401 and "revoked" in r.json()["detail"]


def test_the_token_verifier(settings: Settings, db: Database, keys) -> None:  # type: ignore[no-untyped-def]
    secret = load_secret(settings)
    with db.session() as s:
        row = live_key(s, keys.supervisor)
        assert row is not None
        token, expires = issue(secret, row, 60, now=1_000_000)
        assert expires == 1_000_060
        assert verify(secret, s, token, now=1_000_059.9).prefix == row.prefix
        with pytest.raises(TokenRefused) as err:
            verify(secret, s, token, now=1_000_060)
        assert err.value.status_code == 401 and "expired" in err.value.message


def test_the_viewer_secret_is_private_and_kept(settings: Settings) -> None:
    path = settings.data_dir / SECRET_FILE
    assert not path.exists()
    first = load_secret(settings)
    assert len(first) >= 32 and path.stat().st_mode & 0o777 == 0o600
    assert load_secret(settings) == first  # kept, not replaced
    assert [p.name for p in settings.data_dir.iterdir() if SECRET_FILE in p.name] == [SECRET_FILE]
    shared = settings.model_copy(update={"viewer_secret": "s" * 40})
    assert load_secret(shared) == b"s" * 40
    path.write_text("short\n")
    with pytest.raises(RuntimeError, match="no viewer secret"):
        load_secret(settings)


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
                    open_timeout=PATIENCE_S).close()
        assert err.value.response.status_code == code
        assert text in json.loads(err.value.response.body)["detail"]
    with connect(url, additional_headers={"X-API-Key": keys.supervisor},
                 subprotocols=[VISER_PROTOCOL], open_timeout=PATIENCE_S, max_size=None) as ws:
        assert ws.subprotocol == VISER_PROTOCOL
        received = 0
        while received < 10_000:  # the scene's backlog, binary windows: the cell's meshes
            msg = ws.recv(timeout=PATIENCE_S)
            assert isinstance(msg, bytes)
            received += len(msg)


def test_the_websocket_refuses_other_origins(server: str, keys, worker: str) -> None:  # type: ignore[no-untyped-def]
    url = server.replace("http", "ws") + f"/viewer/{worker}"
    auth = {"X-API-Key": keys.supervisor}
    for origin in ("http://evil.example", "http://127.0.0.1:1", "null", "file://",
                   server.replace("127.0.0.1", "localhost"), server.replace("http", "https")):
        with pytest.raises(InvalidStatus) as err:
            connect(url, origin=Origin(origin), additional_headers=auth,
                    subprotocols=[VISER_PROTOCOL], open_timeout=PATIENCE_S).close()
        assert err.value.response.status_code == 403, origin
        assert "Origin" in json.loads(err.value.response.body)["detail"], origin
    # This server's own origin is let in, with the key as X-API-Key or as Bearer.
    for headers in (auth, {"Authorization": f"Bearer {keys.supervisor}"}):
        with connect(url, origin=Origin(server), additional_headers=headers,
                     subprotocols=[VISER_PROTOCOL], open_timeout=PATIENCE_S, max_size=None) as ws:
            assert isinstance(ws.recv(timeout=PATIENCE_S), bytes)
    # The sandboxed page's opaque origin ("null") only with a viewer token, and a token does
    # not let a foreign origin in.
    token = token_for(server, keys.supervisor)
    with connect(f"{url}/t/{token}", origin=Origin("null"), subprotocols=[VISER_PROTOCOL],
                 open_timeout=PATIENCE_S, max_size=None) as ws:
        assert ws.subprotocol == VISER_PROTOCOL
        assert isinstance(ws.recv(timeout=PATIENCE_S), bytes)
    with pytest.raises(InvalidStatus) as err:
        connect(f"{url}/t/{token}", origin=Origin("http://evil.example"),
                subprotocols=[VISER_PROTOCOL], open_timeout=PATIENCE_S).close()
    assert err.value.response.status_code == 403


@pytest.mark.parametrize(
    ("origin", "host", "scheme", "ok"),
    [(None, "lab:8000", "ws", True), ("http://lab:8000", "lab:8000", "ws", True),
     ("https://Lab.example", "lab.example:443", "wss", True), ("http://lab", "lab:80", "ws", True),
     ("https://lab", "lab:80", "ws", False), ("http://lab:8001", "lab:8000", "ws", False),
     ("http://lab:8000", None, "ws", False), ("ws://lab:8000", "lab:8000", "ws", False),
     # the scheme counts: a page on http may not open the https server's socket, nor back
     ("https://lab:8000", "lab:8000", "ws", False),
     ("http://lab.example", "lab.example", "wss", False),
     ("https://lab.example", "lab.example", "wss", True),
     ("http://lab:8000", "lab:8000", "http", True),
     ("null", "lab:8000", "ws", False)])
def test_origin_rule(origin: str | None, host: str | None, scheme: str, ok: bool) -> None:
    assert (origin_problem(origin, host, scheme) is None) == ok


def test_the_null_origin_needs_a_token() -> None:
    assert origin_problem("null", "lab:8000", "ws", token=True) is None
    assert "viewer token" in (origin_problem("null", "lab:8000", "ws") or "")
    assert origin_problem("http://evil", "lab:8000", "ws", token=True) is not None


@pytest.mark.parametrize(("how", "by"), [("api", "key"), ("database", "key"),
                                         ("api", "token"), ("database", "token")])
def test_the_websocket_closes_when_its_key_is_revoked(  # type: ignore[no-untyped-def]
        server: str, keys, db: Database, worker: str, how: str, by: str) -> None:
    with db.session(write=True) as s:
        key = create_key(s, "night-shift", "supervisor")[1]
    url = server.replace("http", "ws") + f"/viewer/{worker}"
    origin, headers = None, {"X-API-Key": key}
    if by == "token":  # the sandboxed page's socket: its token's key is re-checked
        url, origin, headers = f"{url}/t/{token_for(server, key)}", Origin("null"), {}
    with connect(url, origin=origin, additional_headers=headers, subprotocols=[VISER_PROTOCOL],
                 open_timeout=PATIENCE_S, max_size=None) as ws:
        assert isinstance(ws.recv(timeout=PATIENCE_S), bytes)
        prefix = key.split("_")[1]
        if how == "api":
            with httpx.Client(base_url=server, headers={"X-API-Key": keys.admin},
                              timeout=PATIENCE_S) as admin:
                assert admin.post(f"/api/admin/keys/{prefix}/revoke").status_code == 204
        else:  # `flatcell keys revoke` from another process: this one's key cache is stale
            with db.session(write=True) as s:
                revoke_key(s, prefix)
        # The proxy re-checks the key every 2 s and closes the socket; waited for as long as a
        # slow machine may need, still well short of the token's life (10 minutes), so it is
        # the re-check that closes it.
        revoked = time.monotonic()
        with pytest.raises(ConnectionClosed) as closed:
            while time.monotonic() - revoked < PATIENCE_S:
                ws.recv(timeout=PATIENCE_S)
    assert closed.value.rcvd is not None
    assert closed.value.rcvd.code == 1008 and closed.value.rcvd.reason == "API key revoked"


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
