"""The site's icon: /favicon.ico and /api/favicon.ico answer (they were a 404 on every page)."""

from __future__ import annotations

import httpx
import pytest


@pytest.mark.parametrize("path", ["/favicon.ico", "/api/favicon.ico"])
def test_the_icon_is_served_without_a_key(as_role: dict[str, httpx.Client], path: str) -> None:
    r = as_role["anonymous"].get(path)
    assert r.status_code == 200
    assert r.headers["content-type"] == "image/x-icon"
    assert r.content[:4] == b"\x00\x00\x01\x00"  # an ICO file
    assert r.headers["x-content-type-options"] == "nosniff"


def test_the_pages_name_their_icon(as_role: dict[str, httpx.Client]) -> None:
    page = as_role["anonymous"].get("/").text
    if "not built" not in page:
        assert '<link rel="icon" href="/favicon.ico"' in page
