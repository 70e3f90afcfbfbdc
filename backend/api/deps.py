"""Dependencies: settings, database sessions, the image store and the caller's key.

The cheap ones are ``async def``: FastAPI runs a plain ``def`` dependency in its thread pool,
a hop each (a labelling request had seven), while reading app state needs no thread. The key
is looked up in the process's key cache on the event loop; only a miss goes to a thread for
the database.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Coroutine, Iterator, Mapping
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException, Request, Security, status
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from backend.api.caches import LRU, MISSING
from backend.api.schemas import CandidatePublic
from flatcell.auth import hash_key, last_use_stale, live_key, mark_used, resolve_key
from flatcell.config import Settings
from flatcell.db.models import Annotator, Role
from flatcell.db.session import Database
from flatcell.storage import Store

log = logging.getLogger(__name__)


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    return request.app.state.store


def _db(request: Request) -> Database:
    return request.app.state.db


async def get_db(request: Request) -> Database:
    return _db(request)


def get_read_session(request: Request) -> Iterator[Session]:
    with _db(request).session() as session:
        yield session


async def get_candidate_cache(request: Request) -> LRU[int, list[CandidatePublic]]:
    return request.app.state.candidate_cache


SettingsDep = Annotated[Settings, Depends(get_settings)]
CandidateCache = Annotated[LRU[int, list[CandidatePublic]], Depends(get_candidate_cache)]
StoreDep = Annotated[Store, Depends(get_store)]
ReadSession = Annotated[Session, Depends(get_read_session)]
# Writers open `db.session(write=True)` inside the endpoint, not as a dependency: on SQLite a
# write session holds the process's write lock, and holding it across FastAPI's thread hops
# (dependency entry, endpoint, dependency exit) made writers queue behind each other's hops.
DatabaseDep = Annotated[Database, Depends(get_db)]


def key_from_headers(headers: Mapping[str, str]) -> str | None:
    """The key a request sends: X-API-Key, else Authorization: Bearer <key> (the viewer's
    proxy reads its HTTP requests' and websockets' keys the same way)."""
    key = headers.get("x-api-key")
    if key:
        return key.strip()
    auth = headers.get("authorization", "")
    scheme, _, value = auth.partition(" ")
    if scheme.lower() == "bearer" and value:
        return value.strip()
    return None


def _key_from(request: Request) -> str | None:
    return key_from_headers(request.headers)


def resolve_key_cached(app: FastAPI, key: str) -> Annotator | None:
    """The key's owner, through the process's short-lived key cache."""
    def load() -> Annotator | None:
        with app.state.db.session() as session:
            row = live_key(session, key)
            if row is None:
                return None
            annotator, stale, prefix = row.annotator, last_use_stale(row), row.prefix
        if stale:  # the keys page's "last used", written at most once a minute per key
            try:
                with app.state.db.session(write=True) as session:
                    mark_used(session, prefix)
            except SQLAlchemyError as exc:  # bookkeeping: the request goes on without it
                log.warning("could not record the use of key %s: %s", prefix, exc)
        return annotator

    return app.state.key_cache.get_or_load(hash_key(key), load)


async def resolve_key_async(app: FastAPI, key: str) -> Annotator | None:
    """`resolve_key_cached` from the event loop: a fresh cache entry without a thread hop, the
    database (and the key's last-use write) in the thread pool on a miss."""
    hit = app.state.key_cache.peek(hash_key(key))
    if hit is not MISSING:
        return hit
    return await run_in_threadpool(resolve_key_cached, app, key)


KEY_RECHECK_S = 2.0  # long-lived responses (event streams) re-check their key this often


def key_still_live(request: Request) -> bool:
    """Past the key cache, straight from the database: the request's key is not revoked."""
    key = _key_from(request)
    if key is None:
        return False
    with _db(request).session() as session:
        return resolve_key(session, key) is not None


# The two ways to send a key, as the OpenAPI document's security schemes. get_current_user
# declares them for the document; _key_from reads the same headers (key_still_live too).
API_KEY_HEADER = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="an API key (flatcell keys create, POST /api/admin/keys)")
BEARER = HTTPBearer(auto_error=False, description="the same key as Authorization: Bearer <key>")


async def get_current_user(
    request: Request,
    _header: Annotated[str | None, Security(API_KEY_HEADER)] = None,
    _bearer: Annotated[HTTPAuthorizationCredentials | None, Security(BEARER)] = None,
) -> Annotator:
    key = _key_from(request)
    if key is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "missing API key: send it as the X-API-Key header or as Authorization: Bearer <key>",
            headers={"WWW-Authenticate": "Bearer"},
        )
    user = await resolve_key_async(request.app, key)
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown or revoked API key",
                            headers={"WWW-Authenticate": "Bearer"})
    return user


CurrentUser = Annotated[Annotator, Depends(get_current_user)]


def require(*roles: Role) -> Callable[[Annotator], Coroutine[Any, Any, Annotator]]:
    names = " or ".join(r.value for r in roles)

    async def check(user: CurrentUser) -> Annotator:
        if user.role not in roles:
            raise HTTPException(
                status.HTTP_403_FORBIDDEN,
                f"this needs a {names} key; yours is a {user.role.value} key",
            )
        return user

    return check


Labeller = Annotated[Annotator, Depends(require(Role.demonstrator, Role.supervisor, Role.admin))]
Supervisor = Annotated[Annotator, Depends(require(Role.supervisor, Role.admin))]
Uploader = Annotated[Annotator, Depends(require(Role.supervisor, Role.client, Role.admin))]
Admin = Annotated[Annotator, Depends(require(Role.admin))]
JobClient = Annotated[Annotator, Depends(require(Role.client, Role.supervisor, Role.admin))]
