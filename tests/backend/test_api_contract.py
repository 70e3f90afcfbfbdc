"""What every route promises whatever it is sent (issue 13): integers past the database's 64
bits, text with NUL and bodies over the limit are refused with a 4xx that says why, never a
500; unknown paths and methods under /api answer in JSON with a right Allow; the OpenAPI
document lists each error status with the body the API really sends."""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator

import httpx
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.exc import DataError

from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.session import Database
from tests.backend.test_images_api import upload
from tests.helpers import client, fabric_png, running_server

BIG = 2**63  # one past SQLite's (and PostgreSQL BIGINT's) largest integer
NUL = "a\x00b"
NAMED = "\\x00"  # how each refusal names the character


def assert_refused(r: httpx.Response, status: int, *words: str) -> None:
    assert r.status_code == status, (r.status_code, r.text)
    body = r.json()
    assert isinstance(body["detail"], str), body
    for word in words:
        assert word in body["detail"], (word, body["detail"])


# ---- integers -------------------------------------------------------------------------------
BIG_IN_PATH = [
    f"/api/jobs/{BIG}", f"/api/jobs/{BIG}/trials", f"/api/jobs/{BIG}/events",
    f"/api/images/{BIG}", f"/api/images/{BIG}/png", f"/api/trials/{BIG}",
    f"/api/steps/{BIG}/before.png",
    f"/api/jobs?offset={BIG}", f"/api/images?offset={BIG}", f"/api/annotations?offset={BIG}",
    f"/api/annotations?image_id={BIG}", f"/api/annotations?annotator_id={BIG}",
    f"/api/evaluations?job_id={BIG}",
    f"/api/jobs/-{BIG}", "/api/jobs/0", "/api/jobs?offset=-1",
]


@pytest.mark.parametrize("url", BIG_IN_PATH)
def test_integers_out_of_range_in_paths_and_queries_are_422(
        as_role: dict[str, httpx.Client], url: str) -> None:
    assert_refused(as_role["admin"].get(url), 422, "than or equal to")


BIG_IN_BODY = [
    (f"/api/jobs/{BIG}/cancel", None),
    (f"/api/annotations/{BIG}/review", {"verdict": "accepted"}),
    ("/api/annotation/next", {"exclude": [1, BIG]}),
    ("/api/annotation/submit", {"lease_token": "t", "left_candidate_id": BIG,
                                "right_candidate_id": 1}),
    ("/api/workers/w/replay", {"trial_id": BIG}),
    ("/api/workers/w/replay", {"trial_id": 1, "step_index": 2**31}),
    ("/api/jobs", {"kind": "generate", "params": {"count": 1, "seed_start": BIG}}),
    ("/api/jobs", {"kind": "generate", "params": {"count": 3, "seed_start": 2**31 - 2}}),
    ("/api/jobs", {"kind": "flatten", "params": {"policy": "random", "trials": 1,
                                                 "fault": {"trial": BIG, "step": 0}}}),
    ("/api/jobs", {"kind": "train", "params": {"seed": BIG}}),
    ("/api/jobs", {"kind": "generate", "params": {"count": 1}, "priority": BIG}),
    ("/api/seed-lists", {"name": "big", "seeds": [1, BIG]}),
]


@pytest.mark.parametrize(("url", "body"), BIG_IN_BODY)
def test_integers_out_of_range_in_bodies_are_422(as_role: dict[str, httpx.Client], url: str,
                                                 body: dict | None) -> None:
    r = as_role["admin"].post(url, json=body)
    assert r.status_code == 422, (r.status_code, r.text)
    assert isinstance(r.json()["detail"], str)


def test_the_largest_id_is_a_404(as_role: dict[str, httpx.Client]) -> None:
    assert_refused(as_role["admin"].get(f"/api/jobs/{BIG - 1}"), 404, "does not exist")
    assert_refused(as_role["admin"].get(f"/api/images/{BIG - 1}"), 404, "does not exist")


def test_seeds_run_to_the_last_that_fits(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["client"].post("/api/jobs", json={
        "kind": "generate", "params": {"count": 2, "seed_start": 2**31 - 2}})
    assert r.status_code == 202, r.text
    r = as_role["client"].post("/api/jobs", json={
        "kind": "generate", "params": {"count": 3, "seed_start": 2**31 - 2}})
    assert_refused(r, 422, "runs past the largest seed 2147483647")


@pytest.mark.parametrize(("name", "status"), [
    ("learned/pa@1?what=ever", 422),  # found by the fuzzer: a 500 (ValueError) before
    ("learned/pa@²", 404),  # "²".isdigit(), and int("²") raised
    (f"learned/pa@{BIG}", 404),  # past the version column: OverflowError before
])
def test_odd_learned_policy_names(as_role: dict[str, httpx.Client], name: str,
                                  status: int) -> None:
    r = as_role["client"].get(f"/api/policies/{name.replace('?', '%3F')}/metrics")
    assert r.status_code == status, r.text
    job = {"kind": "flatten", "params": {"policy": name, "trials": 1}}
    assert as_role["client"].post("/api/jobs", json=job).status_code == 422


# ---- NUL ------------------------------------------------------------------------------------
NUL_POSTS = [
    ("/api/admin/keys", {"name": NUL, "role": "client"}),
    ("/api/seed-lists", {"name": NUL, "seeds": [1]}),
    ("/api/jobs", {"kind": "flatten", "params": {"policy": "ran\x00dom", "trials": 1}}),
    ("/api/jobs", {"kind": "evaluate", "params": {"policies": ["random"], "seed_list": NUL}}),
    ("/api/jobs", {"kind": "train", "params": {"pn_from": "learned/a\x00@1"}}),
    ("/api/annotations/1/review", {"verdict": "rejected", "note": NUL}),
    ("/api/annotation/skip", {"lease_token": "t", "reason": NUL}),
    ("/api/annotation/submit", {"lease_token": NUL, "left_candidate_id": 1,
                                "right_candidate_id": 2}),
]


@pytest.mark.parametrize(("url", "body"), NUL_POSTS)
def test_text_with_nul_is_422(as_role: dict[str, httpx.Client], url: str, body: dict) -> None:
    assert_refused(as_role["admin"].post(url, json=body), 422, NAMED)


@pytest.mark.parametrize("url", [
    "/api/seed-lists/a%00b", "/api/policies/learned/a%00@1/metrics", "/api/jobs?kind=a%00",
    "/api/evaluations?policy=a%00", "/api/evaluations/table2?fabric=I%00",
])
def test_nul_in_paths_and_queries_is_422(as_role: dict[str, httpx.Client], url: str) -> None:
    assert_refused(as_role["admin"].get(url), 422, NAMED)


def test_nul_in_names_in_post_paths_and_file_names_is_422(
        as_role: dict[str, httpx.Client]) -> None:
    admin = as_role["admin"]
    assert_refused(admin.post("/api/admin/keys/a%00b/revoke"), 422, NAMED)
    assert_refused(admin.post("/api/workers/w%00/replay", json={"trial_id": 1}), 422, NAMED)
    # httpx writes a NUL in a file name as %00; a raw one takes a hand-made body.
    body = (b'--b\r\nContent-Disposition: form-data; name="files"; filename="a\x00.png"\r\n'
            b"Content-Type: image/png\r\n\r\n" + fabric_png(3) + b"\r\n--b--\r\n")
    r = admin.post("/api/images", content=body,
                   headers={"content-type": "multipart/form-data; boundary=b"})
    assert_refused(r, 422, NAMED)


@pytest.fixture
def pg_server(postgres_url: str, tmp_path) -> Iterator[tuple[str, str]]:  # type: ignore[no-untyped-def]
    """The app on its own fresh database of the session's PostgreSQL server."""
    name = f"nul_{tmp_path.name.replace('-', '_').lower()}"[:60]
    admin_engine = create_engine(postgres_url, isolation_level="AUTOCOMMIT")
    with admin_engine.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    url = postgres_url.rsplit("/", 1)[0] + f"/{name}"
    upgrade(url)
    settings = Settings(data_dir=tmp_path, database_url=url, _env_file=None)  # type: ignore[call-arg]
    db = Database(settings)
    with db.session(write=True) as s:
        key = create_key(s, "ada", "admin")[1]
    try:
        with running_server(settings) as base:
            yield base, key
    finally:
        db.dispose()
        with admin_engine.connect() as c:
            c.execute(text(f'DROP DATABASE "{name}" WITH (FORCE)'))
        admin_engine.dispose()


def test_nul_is_422_on_postgresql_which_refuses_it(postgres_url: str,
                                                   pg_server: tuple[str, str]) -> None:
    engine = create_engine(postgres_url)
    with engine.connect() as c, pytest.raises(DataError):  # why the check exists at all
        c.execute(text("SELECT :v"), {"v": NUL})
    engine.dispose()
    base, key = pg_server
    with client(base, key) as admin:
        for url, body in NUL_POSTS:
            assert_refused(admin.post(url, json=body), 422, NAMED)
        for url in ("/api/seed-lists/a%00b", "/api/jobs?kind=a%00",
                    "/api/evaluations?tier=a%00"):
            assert_refused(admin.get(url), 422, NAMED)
        assert_refused(admin.get(f"/api/jobs/{BIG}"), 422, "than or equal to")
        assert admin.get("/api/seed-lists/table2").status_code == 200  # the database works


# ---- body size ------------------------------------------------------------------------------
def test_a_body_over_the_limit_is_413(settings: Settings, keys) -> None:  # type: ignore[no-untyped-def]
    small = settings.model_copy(update={"max_json_bytes": 4096})
    with running_server(small) as base, client(base, keys.admin) as admin:
        big = {"kind": "generate", "params": {"count": 1, "pad": "x" * 5000}}
        assert_refused(admin.post("/api/jobs", json=big), 413, "4096-byte limit",
                       "FLATCELL_MAX_JSON_BYTES")
        chunks = (part.encode() for part in [json.dumps(big)[:3000], json.dumps(big)[3000:]])
        r = admin.post("/api/jobs", content=chunks, headers={"content-type": "application/json"})
        assert "content-length" not in r.request.headers  # sent chunked: counted as it comes
        assert_refused(r, 413, "4096-byte limit")
        ok = admin.post("/api/jobs", json={"kind": "generate", "params": {"count": 1}})
        assert ok.status_code == 202, ok.text
        # Uploads have their own per-file limit (FLATCELL_MAX_UPLOAD_BYTES), not this one.
        png = fabric_png(5)
        assert len(png) > 4096
        assert upload(admin, ("a.png", png)).status_code == 201


def test_a_content_length_over_the_limit_is_refused_before_the_body(
        settings: Settings, keys) -> None:  # type: ignore[no-untyped-def]
    small = settings.model_copy(update={"max_json_bytes": 4096})
    with running_server(small) as base:
        host, port = base.removeprefix("http://").split(":")
        with socket.create_connection((host, int(port)), timeout=10) as sock:
            sock.sendall((f"POST /api/jobs HTTP/1.1\r\nHost: {host}\r\nX-API-Key: {keys.admin}"
                          "\r\nContent-Type: application/json\r\nContent-Length: 100000000"
                          "\r\n\r\n{").encode())
            head = sock.recv(65536).decode()  # answered without the 100 MB being sent
        assert head.startswith("HTTP/1.1 413"), head
        assert "4096-byte limit" in head
        assert "content-security-policy" in head.lower()  # the security headers still apply


def test_the_default_limit_holds_the_largest_seed_list(as_role: dict[str, httpx.Client],
                                                       settings: Settings) -> None:
    body = {"name": "large", "seeds": list(range(2**31 - 100_000, 2**31))}
    assert len(json.dumps(body)) < settings.max_json_bytes
    r = as_role["supervisor"].post("/api/seed-lists", json=body)
    assert r.status_code == 201, r.text[:200]


# ---- unknown paths and methods --------------------------------------------------------------
@pytest.mark.parametrize(("method", "url", "allow"), [
    ("OPTIONS", "/api/jobs", "GET, POST"),
    ("OPTIONS", "/api/jobs/1", "GET"),
    ("PUT", "/api/jobs/1/cancel", "POST"),
    ("DELETE", "/api/seed-lists", "GET, POST"),
    ("OPTIONS", "/api/viewer/session", "DELETE, POST"),
    ("PATCH", "/api/policies/learned/il@1/metrics", "GET"),
])
def test_a_method_a_path_lacks_is_405_with_its_allow(as_role: dict[str, httpx.Client],
                                                     method: str, url: str, allow: str) -> None:
    r = as_role["admin"].request(method, url)
    assert_refused(r, 405, f"{method} is not a method of")
    assert r.headers["allow"] == allow


def test_an_unknown_api_path_is_a_json_404(as_role: dict[str, httpx.Client]) -> None:
    for method in ("GET", "POST", "OPTIONS"):
        assert_refused(as_role["admin"].request(method, "/api/no/such/thing"), 404,
                       "no API route at /api/no/such/thing")
    assert_refused(as_role["admin"].get("/api/jobs/"), 404, "did you mean /api/jobs?")


def test_the_pages_are_still_served(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["anonymous"].get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]


# ---- event streams --------------------------------------------------------------------------
def test_the_events_of_an_unknown_job_are_a_404_before_any_stream(
        as_role: dict[str, httpx.Client]) -> None:
    with as_role["client"].stream("GET", "/api/jobs/999/events", timeout=5) as r:
        assert r.status_code == 404
        assert r.headers["content-type"] == "application/json"
        assert json.loads(r.read())["detail"] == "job 999 does not exist"


# ---- the OpenAPI document -------------------------------------------------------------------
def test_the_document_lists_each_error_with_the_body_sent(
        as_role: dict[str, httpx.Client]) -> None:
    doc = as_role["anonymous"].get("/openapi.json").json()
    schemas = doc["components"]["schemas"]
    assert "HTTPValidationError" not in schemas
    assert schemas["ErrorBody"]["properties"]["detail"]["type"] == "string"
    assert set(doc["components"]["securitySchemes"]) == {"APIKeyHeader", "HTTPBearer"}
    for path, item in doc["paths"].items():
        for method, op in item.items():
            codes = {int(c) for c in op["responses"]}
            errors = {c for c in codes if c >= 400}
            for code in errors:
                ref = op["responses"][str(code)]["content"]["application/json"]["schema"]
                assert ref == {"$ref": "#/components/schemas/ErrorBody"}, (method, path, code)
            if op.get("security"):
                assert 401 in errors, (method, path)
            if "{" in path:
                assert {404, 422} <= errors, (method, path)
            if "requestBody" in op:
                assert {413, 422} <= errors, (method, path)
    responses = doc["paths"]["/api/jobs/{job_id}/cancel"]["post"]["responses"]
    assert set(responses) == {"202", "401", "403", "404", "409", "422"}
    assert "security" not in doc["paths"]["/api/health"]["get"]


def test_a_validation_error_has_the_documented_shape(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["admin"].get("/api/jobs/abc")
    assert r.status_code == 422
    body = r.json()
    assert body["detail"] == "path.job_id: Input should be a valid integer, unable to parse " \
                             "string as an integer"
    assert body["errors"] == [{"loc": ["path", "job_id"], "type": "int_parsing",
                               "msg": "Input should be a valid integer, unable to parse string "
                                      "as an integer"}]
