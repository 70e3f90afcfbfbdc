"""GET /api/admin/keys: every key with its owner, role, creation, last use and revocation;
never the key or its hash."""

from __future__ import annotations

import datetime as dt

import httpx

from tests.helpers import client


def listed(admin: httpx.Client) -> dict[str, dict]:
    r = admin.get("/api/admin/keys")
    assert r.status_code == 200, r.text
    return {k["prefix"]: k for k in r.json()["data"]}


def test_list_create_use_and_revoke(server: str, as_role: dict[str, httpx.Client]) -> None:
    admin = as_role["admin"]
    r = admin.post("/api/admin/keys", json={"name": "rita", "role": "demonstrator"})
    assert r.status_code == 201, r.text
    made = r.json()
    keys = listed(admin)
    row = keys[made["prefix"]]
    assert row["annotator"]["name"] == "rita" and row["annotator"]["role"] == "demonstrator"
    assert row["last_used_at"] is None and row["revoked_at"] is None
    assert "key" not in row and "key_hash" not in row
    assert made["key"] not in admin.get("/api/admin/keys").text  # shown once, when made
    # Newest first.
    assert next(iter(keys)) == made["prefix"]

    before = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=5)
    with client(server, made["key"]) as rita:
        assert rita.get("/api/auth/me").status_code == 200
    used = listed(admin)[made["prefix"]]["last_used_at"]
    assert used is not None and dt.datetime.fromisoformat(used) >= before

    assert admin.post(f"/api/admin/keys/{made['prefix']}/revoke").status_code == 204
    assert listed(admin)[made["prefix"]]["revoked_at"] is not None
    with client(server, made["key"]) as rita:
        assert rita.get("/api/auth/me").status_code == 401


def test_only_admins_list_keys(as_role: dict[str, httpx.Client]) -> None:
    for role in ("supervisor", "client", "demonstrator"):
        assert as_role[role].get("/api/admin/keys").status_code == 403
    assert as_role["anonymous"].get("/api/admin/keys").status_code == 401


def test_revoking_an_unknown_key_is_404(as_role: dict[str, httpx.Client]) -> None:
    r = as_role["admin"].post("/api/admin/keys/00000000/revoke")
    assert r.status_code == 404 and "no key with prefix" in r.json()["detail"]
