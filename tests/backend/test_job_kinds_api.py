"""GET /api/job-kinds: every kind's params schema, the one POST /api/jobs validates, with its
defaults and limits; forms built from it send what the API takes."""

from __future__ import annotations

import httpx

from flatcell.jobs.params import INTERNAL_KINDS, KINDS


def kinds(c: httpx.Client) -> dict[str, dict]:
    r = c.get("/api/job-kinds")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["count"] == len(body["data"])
    return {k["kind"]: k for k in body["data"]}


def test_every_kind_with_its_schema_defaults_and_limits(as_role: dict[str, httpx.Client]) -> None:
    got = kinds(as_role["supervisor"])
    assert set(got) == set(KINDS) | set(INTERNAL_KINDS)
    assert {k for k, v in got.items() if v["internal"]} == set(INTERNAL_KINDS)
    ev = got["evaluate"]
    assert ev["internal"] is False
    assert "protocol" in ev["description"]
    props = ev["params_schema"]["properties"]
    assert ev["params_schema"]["required"] == ["policies"]
    assert props["max_ops"]["default"] == 10
    assert (props["max_ops"]["minimum"], props["max_ops"]["maximum"]) == (1, 100)
    # A default from a factory is filled in, as the API stores it.
    assert props["fabrics"]["default"] == ["I"]
    assert props["fabrics"]["items"]["enum"] == ["I", "II", "III", "IV"]
    # Policy fields say so: forms offer GET /api/policies there.
    assert props["policies"]["items"]["format"] == "policy"
    assert got["flatten"]["params_schema"]["properties"]["policy"]["format"] == "policy"
    assert got["train"]["params_schema"]["properties"]["sources"]["default"] == ["human", "oracle"]


def test_the_defaults_are_what_the_api_stores(as_role: dict[str, httpx.Client]) -> None:
    """A form that sends the schema's defaults (and the required fields) gets the same job as
    one that sends only the required fields."""
    sup = as_role["supervisor"]
    schema = kinds(sup)["flatten"]["params_schema"]
    defaults = {k: p["default"] for k, p in schema["properties"].items() if "default" in p}
    r1 = sup.post("/api/jobs", json={"kind": "flatten", "params": {
        "policy": "random", "trials": 2, **defaults}})
    r2 = sup.post("/api/jobs", json={"kind": "flatten", "params": {"policy": "random",
                                                                   "trials": 2}})
    assert r1.status_code == r2.status_code == 202, (r1.text, r2.text)
    assert r1.json()["params"] == r2.json()["params"]


def test_who_may_read_the_kinds(as_role: dict[str, httpx.Client]) -> None:
    for role in ("client", "admin"):
        assert as_role[role].get("/api/job-kinds").status_code == 200
    assert as_role["demonstrator"].get("/api/job-kinds").status_code == 403
    assert as_role["anonymous"].get("/api/job-kinds").status_code == 401
