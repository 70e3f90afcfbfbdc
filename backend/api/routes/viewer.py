"""The workers' 3-D viewers, for supervisors only.

viser has no authentication of its own, so each worker binds its viewer to loopback (or to a
private container network) and registers its address with its heartbeat. Browsers reach a
viewer only through `/viewer/{worker_id}/`, which checks a supervisor's key and proxies the
viewer's page and its websocket. An <iframe> cannot send headers: `POST /api/viewer/session`
puts the key in an HttpOnly, SameSite=Strict cookie scoped to /viewer.

The websocket is refused (403 with a message) when its Origin is not this API's own origin:
the Origin's host and port must equal the request's Host header, so a reverse proxy in front
must pass Host through (nginx: ``proxy_set_header Host $host``). A handshake without an
Origin is let in: browsers always send one, so only non-browser clients (scripts, tests) omit
it, and they must send the key themselves. While a websocket is open the key is checked
against the database every ``KEY_RECHECK_S`` seconds; once it is revoked the socket is closed
(1008, "API key revoked").
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
from typing import Annotated
from urllib.parse import urlsplit

import httpx
import websockets
from fastapi import APIRouter, Depends, HTTPException, Request, Response, WebSocket, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy import func, select
from starlette.websockets import WebSocketDisconnect
from websockets.typing import Subprotocol

from backend.api.deps import KEY_RECHECK_S, DatabaseDep, Supervisor, resolve_key_cached
from backend.api.errors import errors
from backend.api.params import NamePath
from backend.api.schemas import ReplayAccepted, ReplayRequest
from flatcell.auth import resolve_key
from flatcell.db.models import Annotator, Role, Step, Trial, WorkerRow, utcnow
from flatcell.db.session import Database
from flatcell.errors import Conflict, InvalidInput, NotFound

VIEWER_COOKIE = "flatcell_viewer"
ALIVE_S = 15.0  # a worker heard from within this long counts as alive
VIEWER_ROLES = (Role.supervisor, Role.admin)
# Hop-by-hop and length headers are the proxy's own business.
SKIP_HEADERS = {"connection", "keep-alive", "transfer-encoding", "content-length",
                "content-encoding", "upgrade"}

router = APIRouter(tags=["viewer"])  # under /api
proxy = APIRouter(include_in_schema=False)  # /viewer/…, outside /api


def is_alive(heartbeat_at: dt.datetime, now: dt.datetime | None = None) -> bool:
    return ((now or utcnow()) - heartbeat_at).total_seconds() <= ALIVE_S


def viewer_path(worker_id: str) -> str:
    return f"/viewer/{worker_id}/"


@router.post("/viewer/session", status_code=204)
def open_viewer_session(request: Request, user: Supervisor, response: Response) -> None:
    """Let this browser's <iframe>s into the 3-D viewers: sets the viewer cookie."""
    key = request.headers.get("x-api-key") or request.headers.get("authorization", "")[7:]
    response.set_cookie(VIEWER_COOKIE, key.strip(), httponly=True, samesite="strict",
                        path="/viewer", secure=request.url.scheme == "https")


@router.delete("/viewer/session", status_code=204)
def close_viewer_session(response: Response) -> None:
    response.delete_cookie(VIEWER_COOKIE, path="/viewer")


@router.post("/workers/{worker_id}/replay", status_code=202, response_model=ReplayAccepted,
             responses=errors(409))
def request_replay(db: DatabaseDep, _: Supervisor, worker_id: NamePath,
                   body: ReplayRequest) -> ReplayAccepted:
    """Ask a worker's viewer to replay a stored trial (one step of it, or all)."""
    with db.session(write=True) as s:
        worker = s.get(WorkerRow, worker_id)
        if worker is None or not is_alive(worker.heartbeat_at):
            raise NotFound(f"worker {worker_id!r} is not running")
        if worker.viewer_url is None:
            raise Conflict(f"worker {worker_id!r} has no 3-D viewer")
        if s.get(Trial, body.trial_id) is None:
            raise NotFound(f"trial {body.trial_id} does not exist")
        q = select(func.count(Step.id)).where(Step.trial_id == body.trial_id,
                                               Step.replay_file.is_not(None))
        if body.step_index is not None:
            if s.scalar(select(func.count(Step.id)).where(
                    Step.trial_id == body.trial_id, Step.index == body.step_index)) == 0:
                raise NotFound(f"trial {body.trial_id} has no step {body.step_index}")
            q = q.where(Step.index == body.step_index)
        steps = s.scalar(q) or 0
        if steps == 0:
            which = "that step" if body.step_index is not None else "that trial"
            raise InvalidInput(f"{which} has no 3-D record to replay (failed operations and "
                               "steps stored before replays existed have none)")
        worker.replay_trial_id = body.trial_id
        worker.replay_step_index = body.step_index
        worker.replay_seq = (worker.replay_seq or 0) + 1
    return ReplayAccepted(worker_id=worker_id, trial_id=body.trial_id,
                          step_index=body.step_index, steps=steps)


# ---- the proxy -----------------------------------------------------------------------------
def _viewer_key(headers: dict[str, str], cookies: dict[str, str]) -> str | None:
    return (headers.get("x-api-key") or cookies.get(VIEWER_COOKIE) or "").strip() or None


def _check(user: Annotator | None, key: str | None) -> None:
    if key is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            "the 3-D viewer needs a supervisor key: open it from the dashboard "
                            "(POST /api/viewer/session) or send X-API-Key")
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown or revoked API key")
    if user.role not in VIEWER_ROLES:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            f"the 3-D viewer is for supervisors; yours is a {user.role.value} key")


DEFAULT_PORTS = {"http": "80", "https": "443"}


def _host_port(host: str, scheme: str) -> str:
    host = host.strip().lower()
    default = DEFAULT_PORTS.get(scheme)
    if default and host.endswith(f":{default}"):
        host = host.removesuffix(f":{default}")
    return host


def origin_problem(origin: str | None, host: str | None) -> str | None:
    """Why a websocket handshake's Origin is refused, or None if it is this API's own (or
    absent: a non-browser client)."""
    if origin is None:
        return None
    parts = urlsplit(origin.strip())
    if parts.scheme not in DEFAULT_PORTS or not parts.netloc:
        return f"Origin {origin!r} is not an http(s) origin"
    if not host or _host_port(parts.netloc, parts.scheme) != _host_port(host, parts.scheme):
        return (f"Origin {origin!r} is not this server's ({host or 'no Host header'}): the 3-D "
                "viewer's websocket is only for the dashboard served from here")
    return None


def _key_still_allowed(db: Database, key: str) -> bool:
    """Straight from the database, past the key cache: the key is live and may view."""
    with db.session() as s:
        user = resolve_key(s, key)
        return user is not None and user.role in VIEWER_ROLES


def _upstream(db: Database, worker_id: str) -> str:
    with db.session() as s:
        worker = s.get(WorkerRow, worker_id)
        if worker is None or not is_alive(worker.heartbeat_at):
            raise NotFound(f"worker {worker_id!r} is not running")
        if worker.viewer_url is None:
            raise Conflict(f"worker {worker_id!r} has no 3-D viewer")
        return worker.viewer_url.rstrip("/")


def _authorised(request: Request) -> Annotator:
    key = _viewer_key(dict(request.headers), request.cookies)
    user = resolve_key_cached(request.app, key) if key else None
    _check(user, key)
    assert user is not None
    return user


@proxy.get("/viewer/{worker_id}/{path:path}")
async def viewer_http(request: Request, worker_id: str, path: str,
                      _: Annotated[Annotator, Depends(_authorised)]) -> Response:
    base = await run_in_threadpool(_upstream, request.app.state.db, worker_id)
    client: httpx.AsyncClient = request.app.state.http
    try:
        up = await client.get(f"{base}/{path}", params=request.query_params)
    except httpx.HTTPError as exc:
        raise HTTPException(status.HTTP_502_BAD_GATEWAY,
                            f"worker {worker_id!r}'s viewer did not answer: {exc}") from None
    headers = {k: v for k, v in up.headers.items() if k.lower() not in SKIP_HEADERS}
    headers["Cache-Control"] = "no-store"
    return Response(up.content, status_code=up.status_code, headers=headers)


@proxy.websocket("/viewer/{worker_id}")  # viser's page connects to its own path, no slash
@proxy.websocket("/viewer/{worker_id}/{path:path}")
async def viewer_ws(websocket: WebSocket, worker_id: str, path: str = "") -> None:
    db: Database = websocket.app.state.db
    key = _viewer_key(dict(websocket.headers), websocket.cookies)
    try:
        problem = origin_problem(websocket.headers.get("origin"), websocket.headers.get("host"))
        if problem:
            raise HTTPException(status.HTTP_403_FORBIDDEN, problem)
        user = await run_in_threadpool(resolve_key_cached, websocket.app, key) if key else None
        _check(user, key)
        base = await run_in_threadpool(_upstream, db, worker_id)
    except (HTTPException, NotFound, Conflict) as exc:
        await _deny(websocket, exc)
        return
    assert key is not None  # _check refused a missing key
    url = "ws" + base.removeprefix("http") + "/" + path
    protocols = [Subprotocol(p.strip()) for p in
                 websocket.headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
    try:
        upstream = await websockets.connect(url, subprotocols=protocols or None, max_size=None,
                                            compression=None, open_timeout=5)
    except (OSError, websockets.WebSocketException, TimeoutError):
        await websocket.close(code=1011)
        return
    await websocket.accept(subprotocol=upstream.subprotocol)

    async def to_viewer() -> None:
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            data = msg.get("bytes")
            await upstream.send(data if data is not None else msg.get("text", ""))

    async def to_browser() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await websocket.send_bytes(data)
            else:
                await websocket.send_text(data)

    async def watch_key() -> None:
        """Return once the key is revoked (or the database says it may no longer view)."""
        while True:
            await asyncio.sleep(KEY_RECHECK_S)
            with contextlib.suppress(Exception):  # a database hiccup is not a revocation
                if not await run_in_threadpool(_key_still_allowed, db, key):
                    return

    watcher = asyncio.create_task(watch_key())
    tasks = [asyncio.create_task(to_viewer()), asyncio.create_task(to_browser()), watcher]
    code, reason = 1000, ""
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        if watcher.done():
            code, reason = status.WS_1008_POLICY_VIOLATION, "API key revoked"
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect,
                                     websockets.WebSocketException, RuntimeError):
                await t
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the browser left first
            await websocket.close(code=code, reason=reason)


async def _deny(websocket: WebSocket, exc: HTTPException | NotFound | Conflict) -> None:
    """Refuse a handshake with its status and a message (a bare 403 where the server cannot
    send a body)."""
    code, detail = ((exc.status_code, exc.detail) if isinstance(exc, HTTPException)
                    else (exc.status_code, exc.message))
    if "websocket.http.response" in websocket.scope.get("extensions", {}):
        await websocket.send_denial_response(JSONResponse({"detail": detail}, status_code=code))
    else:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=str(detail)[:120])
