"""API keys and roles: 401 without a valid key, 403 for the wrong role, health is open."""

from __future__ import annotations

import httpx
import pytest

from tests.helpers import PATIENCE_S, client


def test_health_needs_no_key(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["anonymous"].get("/api/health")
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_login_page_needs_no_key(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["anonymous"].get("/")
    assert r.status_code == 200 and "flatcell" in r.text


@pytest.mark.parametrize("path", ["/api/auth/me", "/api/annotation/progress", "/api/images"])
def test_missing_key_is_401(as_role: dict[str, httpx.Client], path: str) -> None:
    r = as_role["anonymous"].get(path)
    assert r.status_code == 401
    assert "missing API key" in r.json()["detail"]


def test_wrong_key_is_401(server: str) -> None:
    for key in ("nonsense", "fc_00000000_notarealkey", "fc_xx"):
        with client(server, key) as c:
            r = c.get("/api/auth/me")
        assert r.status_code == 401 and r.json()["detail"] == "unknown or revoked API key"


def test_bearer_header_works(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with httpx.Client(base_url=server, headers={"Authorization": f"Bearer {keys.supervisor}"},
                      timeout=PATIENCE_S) as c:
        assert c.get("/api/auth/me").json()["role"] == "supervisor"


def test_demonstrator_cannot_reach_admin_or_uploads(as_role: dict[str, httpx.Client]) -> None:
    demo = as_role["demonstrator"]
    r = demo.post("/api/admin/keys", json={"name": "eve", "role": "admin"})
    assert r.status_code == 403
    assert r.json()["detail"] == "this needs a admin key; yours is a demonstrator key"
    assert demo.get("/api/admin/annotators").status_code == 403
    assert demo.get("/api/export/coco").status_code == 403
    assert demo.get("/api/images").status_code == 403


def test_client_keys_cannot_label(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["client"].post("/api/annotation/next", json={})
    assert r.status_code == 403 and "client key" in r.json()["detail"]


def test_admin_creates_and_revokes_keys(as_role: dict[str, httpx.Client], server: str) -> None:
    admin = as_role["admin"]
    r = admin.post("/api/admin/keys", json={"name": "eve", "role": "demonstrator"})
    assert r.status_code == 201
    body = r.json()
    assert body["annotator"]["role"] == "demonstrator" and body["key"].startswith("fc_")
    with client(server, body["key"]) as eve:
        assert eve.get("/api/auth/me").json()["name"] == "eve"
        assert admin.post(f"/api/admin/keys/{body['prefix']}/revoke").status_code == 204
        assert eve.get("/api/auth/me").status_code == 401
    # A second key for the same name must keep its role.
    r = admin.post("/api/admin/keys", json={"name": "eve", "role": "admin"})
    assert r.status_code == 409 and "already exists with role demonstrator" in r.json()["detail"]
    r = admin.post("/api/admin/keys", json={"name": "zed", "role": "overlord"})
    assert r.status_code == 422 and "role" in r.json()["detail"]


def test_a_client_sees_no_uploads_file_names(as_role: dict[str, httpx.Client]) -> None:
    """Issue 19.8: GET /api/images gave a client every upload's original file name. An image
    does not record its uploader, so a client's list names none; its own upload's answer
    names its files; supervisors and admins see every name."""
    from tests.helpers import fabric_png

    r = as_role["supervisor"].post("/api/images",
                                   files=[("files", ("lab-a-secret-batch.png", fabric_png(11)))])
    assert r.status_code == 201, r.text
    r = as_role["client"].post("/api/images", files=[("files", ("mine.png", fabric_png(12)))])
    assert r.status_code == 201 and r.json()["data"][0]["original_name"] == "mine.png"
    listed = as_role["client"].get("/api/images")
    assert listed.status_code == 200 and listed.json()["count"] == 2
    assert [i["original_name"] for i in listed.json()["data"]] == [None, None]
    assert "lab-a-secret-batch" not in listed.text
    for role in ("supervisor", "admin"):
        names = [i["original_name"] for i in as_role[role].get("/api/images").json()["data"]]
        assert names == ["lab-a-secret-batch.png", "mine.png"]
