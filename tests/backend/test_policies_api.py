"""GET /api/policies names each built-in with the version its trials and steps record."""

from __future__ import annotations

import httpx

from flatcell.policies import make_policy
from sim.oracle import OraclePolicy


def test_builtin_versions_are_the_policies_own(as_role: dict[str, httpx.Client]) -> None:
    listed = {p["name"]: p for p in as_role["client"].get("/api/policies").json()["data"]
              if p["kind"] == "builtin"}
    assert set(listed) == {"random", "wrinkle", "oracle"}
    for name in ("random", "wrinkle"):
        assert listed[name]["version"] == make_policy(name).version
    # The wrinkle baseline's outline fix made it version 2 (trials record "2").
    assert listed["wrinkle"]["version"] == "2"
    assert listed["oracle"]["version"] == OraclePolicy.version
