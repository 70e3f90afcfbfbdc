"""Upload limits (issue 13): the API's memory stays flat whatever is sent, every limit is a 413
that names it as soon as it is passed, a refused batch leaves no file, a lost file is a 404."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from bench.server import api_server
from flatcell.config import Settings
from flatcell.db.models import Image, Step, Trial
from flatcell.db.session import Database
from flatcell.storage import Store
from tests.conftest import Keys
from tests.helpers import client, fabric_png, running_server
from tests.memory import MIB, peak, reset_peak, rss
from tests.pngs import big_fabric_png, bomb_png

pytestmark = pytest.mark.heavy

BOUNDARY = "flatcell-test-boundary"


def multipart(files: list[tuple[str, int]], block: bytes) -> Iterator[bytes]:
    """A multipart body streamed piece by piece: each file is ``block`` repeated n times, so
    the test never holds the whole body either."""
    for name, n in files:
        yield (f"--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"files\"; "
               f"filename=\"{name}\"\r\nContent-Type: application/octet-stream\r\n\r\n").encode()
        for _ in range(n):
            yield block
        yield b"\r\n"
    yield f"--{BOUNDARY}--\r\n".encode()


def post_stream(c: httpx.Client, body: Iterator[bytes]) -> httpx.Response:
    # A generator body goes chunked: no Content-Length, so the server can only count.
    return c.post("/api/images", content=body, timeout=120,
                  headers={"Content-Type": f"multipart/form-data; boundary={BOUNDARY}"})


def upload(c: httpx.Client, *files: tuple[str, bytes]) -> httpx.Response:
    return c.post("/api/images", files=[("files", f) for f in files])


def stored(store: Store) -> list[Path]:
    return [p for d in (store.images, store.originals) if d.exists()
            for p in d.rglob("*") if p.is_file()]


def image_rows(db: Database) -> int:
    with db.session() as s:
        return s.scalar(select(func.count(Image.id))) or 0


def test_upload_memory_stays_flat(settings: Settings, keys: Keys, db: Database,
                                  store: Store) -> None:
    """The attacks of issue 13 against the real server, its peak resident memory read from
    /proc: 25 files of 19 MB of junk (475 MB: over the 256 MiB request limit), 10 of them
    (190 MB: under it, every one refused as not an image), a 39-megapixel PNG of 0.3 MB (117 MB
    of pixels), a 20000×20000 bomb. Each stays within 100 MB of the idle server."""
    junk = os.urandom(MIB)
    # `flatcell serve` as its own process, so its memory is its own
    with api_server(settings.data_dir, start_timeout_s=60) as (base, proc), \
            client(base, keys.supervisor) as c:
        pid = proc.pid
        assert upload(c, ("warm.png", fabric_png(1))).status_code == 201  # imports, caches
        assert post_stream(c, multipart([("warm.bin", 1)], junk)).status_code == 422
        idle = rss(pid)
        peaks: dict[str, int] = {}

        def measured(label: str, send: object) -> httpx.Response:
            reset_peak(pid)
            r = send()  # type: ignore[operator]
            peaks[label] = peak(pid) - idle
            return r

        r = measured("25 × 19 MB", lambda: post_stream(
            c, multipart([(f"junk{i}.bin", 19) for i in range(25)], junk)))
        assert r.status_code == 413, r.text
        assert "268435456-byte limit for one request" in r.json()["detail"]
        assert "FLATCELL_MAX_UPLOAD_REQUEST_BYTES" in r.json()["detail"]

        r = measured("10 × 19 MB", lambda: post_stream(
            c, multipart([(f"junk{i}.bin", 19) for i in range(10)], junk)))
        assert r.status_code == 422 and "junk0.bin: not an image" in r.json()["detail"]

        big = big_fabric_png(6250, 6250)
        assert len(big) < MIB
        r = measured("39 Mpx PNG", lambda: upload(c, ("big.png", big)))
        assert r.status_code == 201, r.text
        assert r.json()["data"][0]["width"] == 256
        assert r.json()["data"][0]["coverage"] == pytest.approx(1.0, abs=0.05)  # ¼ of 256²

        r = measured("bomb", lambda: upload(c, ("bomb.png", bomb_png(20000, 20000))))
        assert r.status_code == 413
        assert "20000×20000 pixels is over the 40000000-pixel limit" in r.json()["detail"]
    print({k: f"{v / MIB:.0f} MiB" for k, v in peaks.items()}, f"idle {idle / MIB:.0f} MiB")
    for label, grown in peaks.items():
        assert grown < 100 * MIB, f"{label}: the peak rose {grown / MIB:.0f} MiB above idle"
    assert image_rows(db) == 2 and len(stored(store)) == 4  # warm.png and big.png


@pytest.fixture
def limited(settings: Settings, keys: Keys) -> Iterator[httpx.Client]:
    """A server with small limits: 3 files, 200 kB a request, 100 kB a file."""
    settings.max_upload_files = 3
    settings.max_upload_request_bytes = 200_000
    settings.max_upload_bytes = 100_000
    with running_server(settings) as base, client(base, keys.supervisor) as c:
        yield c


def test_each_limit_is_a_413_that_names_it(limited: httpx.Client, db: Database,
                                           store: Store) -> None:
    small = fabric_png(2, size=128)
    assert len(small) < 40_000
    r = upload(limited, *[(f"f{i}.png", small) for i in range(4)])
    assert r.status_code == 413
    assert r.json()["detail"] == ("more than 3 files in one upload; send at most 3 per request "
                                  "(FLATCELL_MAX_UPLOAD_FILES)")
    # Content-Length over the request limit: refused before the body is read.
    r = upload(limited, *[(f"f{i}.png", os.urandom(70_000)) for i in range(3)])
    assert r.status_code == 413 and "200000-byte limit for one request" in r.json()["detail"]
    # The same without a Content-Length (chunked): refused once the count passes it.
    # (three files of 80 kB: each under the per-file limit, 240 kB together)
    r = post_stream(limited, multipart([("a.bin", 2), ("b.bin", 2), ("c.bin", 2)],
                                       os.urandom(40_000)))
    assert r.status_code == 413 and "200000-byte limit for one request" in r.json()["detail"]
    r = post_stream(limited, multipart([("huge.png", 3)], os.urandom(40_000)))
    assert r.status_code == 413
    assert r.json()["detail"] == ("huge.png: over the 100000-byte upload limit for one file "
                                  "(FLATCELL_MAX_UPLOAD_BYTES)")
    assert image_rows(db) == 0 and stored(store) == []
    # Under every limit: taken.
    assert upload(limited, ("ok.png", small)).status_code == 201


def test_the_key_is_checked_before_the_body_is_read(limited: httpx.Client) -> None:
    with httpx.Client(base_url=str(limited.base_url)) as anonymous:
        r = post_stream(anonymous, multipart([("a.bin", 30)], os.urandom(40_000)))
    assert r.status_code == 401  # not a 413: nothing of the body was looked at


def test_malformed_uploads_are_4xx(as_role: dict[str, httpx.Client]) -> None:
    c = as_role["supervisor"]
    mp = {"Content-Type": "multipart/form-data; boundary=x"}
    r = c.post("/api/images", content=b"--x\r\nno headers end", headers=mp)
    assert r.status_code == 400 and "the multipart body is malformed" in r.json()["detail"]
    cut = b'--x\r\nContent-Disposition: form-data; name="files"; filename="a.png"\r\n\r\n\x89PNG'
    r = c.post("/api/images", content=cut, headers=mp)
    assert r.status_code == 400 and "ends before its closing boundary" in r.json()["detail"]
    r = c.post("/api/images", content=b"whatever",
               headers={"Content-Type": "multipart/form-data"})
    assert r.status_code == 400 and "boundary" in r.json()["detail"]
    r = c.post("/api/images", files={"other": ("a.png", fabric_png(1))})
    assert r.status_code == 422 and "'files' field" in r.json()["detail"]
    r = c.post("/api/images", files={"files": ("a.png", fabric_png(1))},
               data={"fabric": "x" * 5000})
    assert r.status_code == 413 and "'fabric' is over 1024 bytes" in r.json()["detail"]


def test_a_refused_batch_leaves_no_file_and_no_row(as_role: dict[str, httpx.Client],
                                                  db: Database, store: Store) -> None:
    """Good files and one that is not an image: 422, and neither rows nor files (images/,
    originals/) of the good ones, which were decoded and analysed first."""
    r = upload(as_role["supervisor"], ("good1.png", fabric_png(3)), ("good2.png", fabric_png(4)),
               ("notes.txt", b"not an image"))
    assert r.status_code == 422 and "notes.txt: not an image" in r.json()["detail"]
    assert image_rows(db) == 0 and stored(store) == []
    # The same bytes later, alone: taken, and their files are there.
    assert upload(as_role["supervisor"], ("good1.png", fabric_png(3))).status_code == 201
    assert len(stored(store)) == 2


def test_a_bomb_is_413_with_the_pixel_limit(as_role: dict[str, httpx.Client],
                                            db: Database) -> None:
    r = upload(as_role["supervisor"], ("bomb.png", bomb_png(20000, 20000)))
    assert r.status_code == 413
    assert r.json()["detail"] == ("bomb.png: 20000×20000 pixels is over the "
                                  "40000000-pixel limit")
    assert image_rows(db) == 0


def test_a_missing_file_is_404_not_500(as_role: dict[str, httpx.Client], db: Database,
                                       store: Store) -> None:
    sup = as_role["supervisor"]
    image = upload(sup, ("a.png", fabric_png(5))).json()["data"][0]
    assert sup.get(image["png_url"]).status_code == 200
    store.image_path(image["sha256"]).unlink()
    r = sup.get(image["png_url"])
    assert r.status_code == 404
    assert r.json()["detail"] == f"image {image['id']}'s file is missing from the store"

    job = as_role["client"].post("/api/jobs", json={
        "kind": "flatten", "params": {"policy": "random", "trials": 1, "max_ops": 1}}).json()
    sha = store.put_step_png(fabric_png(6))
    with db.session(write=True) as s:
        trial = Trial(job_id=job["id"], index=0, policy="random", policy_version="1",
                      fabric="I", tier="buckles", seed=1, initial_coverage=0.7)
        s.add(trial)
        s.flush()
        step = Step(trial_id=trial.id, index=0, status="ok", before_sha=sha, after_sha=sha,
                    coverage_before=0.7, action_px=[1, 2, 3, 4])
        s.add(step)
        s.flush()
        step_id = step.id
    assert sup.get(f"/api/steps/{step_id}/before.png").status_code == 200
    store.step_path(sha).unlink()
    for which in ("before", "after"):
        r = sup.get(f"/api/steps/{step_id}/{which}.png")
        assert r.status_code == 404, r.text
        assert r.json()["detail"] == f"step {step_id}'s {which} image is missing from the store"


# ---- every route's body bounded, the key checked before it (issue 19.2) ----------------------
MISSING_KEY = ("missing API key: send it as the X-API-Key header or as "
               "Authorization: Bearer <key>")


@dataclass
class RawAnswer:
    status: int
    headers: dict[str, str]
    detail: str
    sent: int  # body bytes the client had sent when the answer came
    total: int  # body bytes it meant to send


def raw_post(base: str, path: str, total: int, *, headers: dict[str, str] | None = None,
             chunked: bool = False, content_type: str = "multipart/form-data; boundary=x",
             ) -> RawAnswer:
    """POST ``total`` body bytes over a raw socket: one thread sends the body (1 MiB at a time,
    with Content-Length or chunked) while this one waits for the answer, so an answer given
    before the body is read comes while most of it is still unsent."""
    host, port = base.removeprefix("http://").split(":")
    head = [f"POST {path} HTTP/1.1", f"Host: {host}", f"Content-Type: {content_type}",
            "Transfer-Encoding: chunked" if chunked else f"Content-Length: {total}",
            *(f"{k}: {v}" for k, v in (headers or {}).items())]
    sent = 0
    block = b"--x\r\n" + bytes(MIB - 5)
    with socket.create_connection((host, int(port)), timeout=120) as sock:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode())

        def send_body() -> None:
            nonlocal sent
            try:
                while sent < total:
                    piece = block[:total - sent]
                    sock.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n"
                                 if chunked else piece)
                    sent += len(piece)
                if chunked:
                    sock.sendall(b"0\r\n\r\n")
            except OSError:  # the server answered and closed: the rest is not wanted
                pass

        sender = threading.Thread(target=send_body, daemon=True)
        sender.start()
        reply = b""
        while b"\r\n\r\n" not in reply:
            data = sock.recv(65536)
            assert data, f"the connection closed without an answer ({reply!r})"
            reply += data
        at_answer = sent
        head_bytes, _, body = reply.partition(b"\r\n\r\n")
        lines = head_bytes.decode("latin-1").split("\r\n")
        answer_headers = {k.lower(): v.strip() for k, _, v in
                          (line.partition(":") for line in lines[1:])}
        while len(body) < int(answer_headers.get("content-length", "0")):
            data = sock.recv(65536)
            if not data:
                break
            body += data
        with contextlib.suppress(OSError):  # the server may have closed it already
            sock.shutdown(socket.SHUT_RDWR)
        sender.join(timeout=60)
    return RawAnswer(int(lines[0].split()[1]), answer_headers,
                     json.loads(body)["detail"], at_answer, total)


def test_a_body_is_bounded_by_its_route_and_refused_without_a_key_before_it_is_read(
        settings: Settings, keys: Keys) -> None:
    """Issue 19.2: POST /api/jobs with no key and a 150 MB multipart body was a 401 after the
    body had been read (6.2 s, the API 130 → 423 MB). Against `flatcell serve` in its own
    process: without a key, or with an unknown one, a route that needs a key answers 401 while
    most of the body is unsent; with a key, a multipart body to a JSON route is held to
    FLATCELL_MAX_JSON_BYTES (by Content-Length before it is read, by the count when chunked);
    the upload route keeps its own limit. The API's peak stays within 60 MB of idle."""
    with api_server(settings.data_dir, start_timeout_s=60) as (base, proc):
        pid = proc.pid
        # warm: the key cache, the threadpool, a 401 and a 413 of each kind
        with client(base, keys.client) as c:
            assert c.get("/api/auth/me").status_code == 200
        raw_post(base, "/api/jobs", 4 * MIB)
        raw_post(base, "/api/jobs", 4 * MIB, headers={"X-API-Key": keys.client}, chunked=True)
        idle = rss(pid)
        peaks: dict[str, int] = {}

        def measured(label: str, path: str, total: int, **kw: object) -> RawAnswer:
            reset_peak(pid)
            answer = raw_post(base, path, total, **kw)  # type: ignore[arg-type]
            peaks[label] = peak(pid) - idle
            return answer

        for path in ("/api/jobs", "/api/annotation/submit", "/api/admin/keys", "/api/images"):
            for chunked in (False, True):
                a = measured(f"no key, {path}, chunked={chunked}", path, 150 * MIB,
                             chunked=chunked)
                assert a.status == 401, a
                assert a.detail == MISSING_KEY
                assert a.headers["www-authenticate"] == "Bearer"
                assert a.sent < a.total // 2, f"{path}: the answer waited for the body ({a})"
        a = measured("unknown key", "/api/jobs", 150 * MIB,
                     headers={"Authorization": "Bearer fc_00000000_notarealkey"})
        assert a.status == 401 and a.detail == "unknown or revoked API key", a
        assert a.sent < a.total // 2, a

        json_limit = (f"the request body is over the {settings.max_json_bytes}-byte limit "
                      "(FLATCELL_MAX_JSON_BYTES)")
        for chunked in (False, True):
            a = measured(f"client key, /api/jobs, chunked={chunked}", "/api/jobs", 150 * MIB,
                         headers={"X-API-Key": keys.client}, chunked=chunked)
            assert a.status == 413 and a.detail == json_limit, a
            assert a.sent < a.total // 2, a
        # The same JSON limit for a body of any type, and to a path no route takes.
        a = measured("text/plain", "/api/annotation/next", 150 * MIB, chunked=True,
                     headers={"X-API-Key": keys.demonstrator}, content_type="text/plain")
        assert a.status == 413 and a.detail == json_limit, a
        a = measured("no route", "/api/no/such/thing", 150 * MIB)
        assert a.status == 413 and a.detail == json_limit, a
        # The upload route: its own limit, before the body when Content-Length says so.
        a = measured("upload, over its limit", "/api/images", 300 * MIB,
                     headers={"X-API-Key": keys.supervisor})
        assert a.status == 413, a
        assert a.detail == (f"the upload is over the {settings.max_upload_request_bytes}-byte "
                            "limit for one request (FLATCELL_MAX_UPLOAD_REQUEST_BYTES); send "
                            "the files in smaller batches")
        assert a.sent < 150 * MIB, a
    print({k: f"{v / MIB:.0f} MiB" for k, v in peaks.items()}, f"idle {idle / MIB:.0f} MiB")
    for label, grown in peaks.items():
        assert grown < 60 * MIB, f"{label}: the peak rose {grown / MIB:.0f} MiB above idle"


def test_a_public_route_stays_public_with_a_body(as_role: dict[str, httpx.Client]) -> None:
    """The key is checked before the body only where the route needs one."""
    anonymous = as_role["anonymous"]
    r = anonymous.request("GET", "/api/health", content=b'{"x": 1}',
                          headers={"Content-Type": "application/json"})
    assert r.status_code == 200, r.text
    # A body to a protected route: the same 401s as without one, messages included.
    with client(str(anonymous.base_url), "fc_nope") as unknown:
        pairs = ((anonymous, MISSING_KEY), (unknown, "unknown or revoked API key"))
        answers = [(c.post("/api/jobs", json={"kind": "generate", "params": {"count": 1}}),
                    c.get("/api/jobs"), detail) for c, detail in pairs]
    for with_body, without, detail in answers:
        for r in (with_body, without):
            assert r.status_code == 401 and r.json() == {"detail": detail}, r.text
            assert r.headers["www-authenticate"] == "Bearer"
    # A valid key and a body under the limit: taken, as before.
    ok = as_role["client"].post("/api/jobs", json={"kind": "generate", "params": {"count": 1}})
    assert ok.status_code == 202, ok.text
