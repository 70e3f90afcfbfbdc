"""HTTP plumbing of the API that no route sees: the request body limit, and the answer for a
path under /api that no route takes or a method a path does not have.

- `BodyLimit`: a request body over ``max_bytes`` is refused with 413 and ErrorBody, before it
  is read when Content-Length says so, and as soon as the count passes the limit when it does
  not (chunked). Multipart bodies (image uploads) are left to their route, which limits each
  file to FLATCELL_MAX_UPLOAD_BYTES.
- `ApiFallback`, mounted at /api after every API route: a path no route takes is a 404 with
  ErrorBody, a method the path does not have (OPTIONS included: the API serves its pages from
  its own origin and configures no CORS) a 405 with ErrorBody and an Allow header that lists
  every method of the path, gathered over all its routes. Without it the frontend's static
  mount at / answered those with its own 405 (Allow: GET, HEAD) or 404 page.
"""

from __future__ import annotations

from collections.abc import Callable

from fastapi import HTTPException
from fastapi.responses import JSONResponse
from starlette.routing import BaseRoute
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.api.errors import api_routes


def _header(scope: Scope, name: bytes) -> str | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value.decode("latin-1")
    return None


class BodyLimit:
    """Pure ASGI middleware: request bodies of at most ``max_bytes`` (multipart excepted)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    def message(self) -> str:
        return (f"the request body is over the {self.max_bytes}-byte limit "
                "(FLATCELL_MAX_JSON_BYTES)")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        content_type = (_header(scope, b"content-type") or "").lower()
        if scope["type"] != "http" or content_type.startswith("multipart/form-data"):
            await self.app(scope, receive, send)
            return
        length = _header(scope, b"content-length")
        if length is not None and length.strip().isdigit() and int(length) > self.max_bytes:
            await JSONResponse({"detail": self.message()}, status_code=413,
                               headers={"Connection": "close"})(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    # FastAPI re-raises an HTTPException met while reading the body, and its
                    # handler answers 413 with ErrorBody.
                    raise HTTPException(413, self.message())
            return message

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
