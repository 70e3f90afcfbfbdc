"""HTTP plumbing of the API that no route sees: the request body limit, and the answer for a
path under /api that no route takes or a method a path does not have.

- `BodyLimit`, in front of every route, whatever the body's content type: a route that needs a
  key refuses a request without a live one (401, the messages of backend.api.deps) before a
  byte of its body is read; then a body over its route's limit is refused with 413 and
  ErrorBody, before it is read when Content-Length says so, and as soon as the count passes
  the limit when it does not (chunked). The limit is the route's own: an upload route (one
  that documents a multipart/form-data body: POST /api/images) takes
  FLATCELL_MAX_UPLOAD_REQUEST_BYTES, and checks FLATCELL_MAX_UPLOAD_BYTES a file and
  FLATCELL_MAX_UPLOAD_FILES itself (backend.api.uploads); every other route, and a path no
  route takes, FLATCELL_MAX_JSON_BYTES. A multipart body sent to a JSON route is bounded by the
  JSON limit like any other. docs/api-limits.md.
- `ApiFallback`, mounted at /api after every API route: a path no route takes is a 404 with
  ErrorBody, a method the path does not have (OPTIONS included: the API serves its pages from
  its own origin and configures no CORS) a 405 with ErrorBody and an Allow header that lists
  every method of the path, gathered over all its routes. Without it the frontend's static
  mount at / answered those with its own 405 (Allow: GET, HEAD) or 404 page.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from fastapi import HTTPException
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.datastructures import Headers
from starlette.routing import BaseRoute
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api.caches import LRU
from backend.api.deps import key_from_headers, resolve_key_async
from backend.api.errors import api_routes, needs_key, takes_upload
from backend.api.uploads import request_too_big

log = logging.getLogger(__name__)


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


# The answers of backend.api.deps.get_current_user, word for word.
MISSING_KEY = ("missing API key: send it as the X-API-Key header or as "
               "Authorization: Bearer <key>")
UNKNOWN_KEY = "unknown or revoked API key"


@dataclass(frozen=True)
class _Rule:
    """One route's body rules."""

    route: Any  # a RouteContext (its path_regex and methods are the effective route's)
    max_bytes: int
    message: str  # the 413's detail
    needs_key: bool


class BodyLimit:
    """Pure ASGI middleware: each route's body limit, and its key checked before its body."""

    def __init__(self, app: ASGIApp, max_bytes: int, upload_bytes: int | None = None) -> None:
        self.app = app
        self.max_bytes = max_bytes  # FLATCELL_MAX_JSON_BYTES: every route but uploads
        self.upload_bytes = max_bytes if upload_bytes is None else upload_bytes
        self._rules: list[_Rule] | None = None  # from the app's routes, at the first request
        # (method, path) → its rule's place in _rules (-1: none), so a request matches the
        # route regexes once per path, not on every request.
        self._matched = LRU[tuple[str, str], int](maxsize=4096)

    def message(self) -> str:
        return (f"the request body is over the {self.max_bytes}-byte limit "
                "(FLATCELL_MAX_JSON_BYTES)")

    def rules(self, app: Any) -> list[_Rule]:
        if self._rules is None:
            rules = []
            for route in iter_route_contexts(app.routes):
                if not isinstance(route.original_route, APIRoute):
                    continue
                upload = takes_upload(route)
                rules.append(_Rule(route, self.upload_bytes if upload else self.max_bytes,
                                   request_too_big(self.upload_bytes) if upload
                                   else self.message(), needs_key(route)))
            self._rules = rules
        return self._rules

    def rule(self, scope: Scope) -> _Rule | None:
        """The rule of the route that takes the request (path and method), if one does."""
        if "app" not in scope:
            return None
        path, method = scope["path"], scope["method"]
        rules = self.rules(scope["app"])

        def match() -> int:
            for i, rule in enumerate(rules):
                if method in (rule.route.methods or ()) and rule.route.path_regex.match(path):
                    return i
            return -1

        i = self._matched.get_or_load((method, path), match)
        return rules[i] if i >= 0 else None

    async def refused(self, scope: Scope, rule: _Rule | None) -> Response | None:
        """401 for a protected route without a live key, from the headers alone (the key cache
        on the event loop; the database in a thread only on a miss)."""
        if rule is None or not rule.needs_key:
            return None
        key = key_from_headers(Headers(scope=scope))  # X-API-Key, else Bearer, as routes read it
        if key is not None:
            try:
                user = await resolve_key_async(scope["app"], key)
            except Exception:
                log.debug("key check before the body deferred to the route", exc_info=True)
                return None
            if user is not None:
                return None
        return JSONResponse({"detail": MISSING_KEY if key is None else UNKNOWN_KEY},
                            status_code=401,
                            headers={"WWW-Authenticate": "Bearer", "Connection": "close"})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        chunked = _header(scope, b"transfer-encoding") is not None
        if not chunked and (length is None or length.strip() in ("", "0")):
            await self.app(scope, receive, send)  # no body: nothing to limit or to guard
            return
        rule = self.rule(scope)
        answer = await self.refused(scope, rule)
        if answer is not None:
            await answer(scope, receive, send)
            return
        max_bytes = rule.max_bytes if rule is not None else self.max_bytes
        message = rule.message if rule is not None else self.message()
        if length is not None and length.strip().isdigit() and int(length) > max_bytes:
            await JSONResponse({"detail": message}, status_code=413,
                               headers={"Connection": "close"})(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message_ = await receive()
            if message_["type"] == "http.request":
                seen += len(message_.get("body", b""))
                if seen > max_bytes:
                    # FastAPI re-raises an HTTPException met while reading the body, and its
                    # handler answers 413 with ErrorBody.
                    raise HTTPException(413, message)
            return message_

        await self.app(scope, limited, send)


class ApiFallback:
    """The ASGI app mounted at /api after the API's routes: 404 or 405, both with ErrorBody."""

    def __init__(self, routes: Callable[[], list[BaseRoute]]) -> None:
        self.routes = routes

    def allowed(self, path: str) -> list[str]:
        methods: set[str] = set()
        for route in api_routes(self.routes()):
            if route.path_regex.match(path):
                methods |= set(route.methods)
        return sorted(methods)  # no HEAD: FastAPI's routes do not answer it

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":  # a websocket to an unknown path: refuse the handshake
            await send({"type": "websocket.close", "code": 1008})
            return
        path = scope["path"]  # a Mount keeps the whole path (and sets root_path)
        allowed = self.allowed(path)
        if allowed:
            response = JSONResponse(
                {"detail": f"{scope['method']} is not a method of {path}; it has "
                           f"{', '.join(allowed)}"},
                status_code=405, headers={"Allow": ", ".join(allowed)})
        else:
            hint = (f" (did you mean {path.rstrip('/')}?)"
                    if path.endswith("/") and self.allowed(path.rstrip("/")) else "")
            response = JSONResponse({"detail": f"no API route at {path}{hint}: see /docs"},
                                    status_code=404)
        await response(scope, receive, send)
