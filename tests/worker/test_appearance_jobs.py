"""A job on a varied picture: its trials record their appearance; with the old pipeline a
dark cloth on a wooden floor is refused, in words, and never counted as flattened; with the
background model the same start is acted on, and each step carries its mask outline."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatcell.config import Settings
from tests.helpers import PATIENCE_S, client
from tests.worker.helpers import start_worker, stop, wait_for

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]


def test_a_wood_floor_evaluation_refuses_the_old_pipeline_and_acts_with_the_new(  # type: ignore[no-untyped-def]
        server: str, keys, settings: Settings, tmp_path: Path) -> None:
    worker = start_worker(settings, log=tmp_path / "worker.log", viewer=False)
    try:
        with client(server, keys.client) as c:
            jobs = {}
            for perception in ("white-on-black", "auto"):
                body = {"kind": "evaluate", "params": {
                    "policies": ["wrinkle"], "seeds": 1, "max_ops": 1,
                    "appearance": "wood-floor", "perception": perception}}
                r = c.post("/api/jobs", json=body)
                assert r.status_code == 202, r.text
                jobs[perception] = r.json()["id"]

            def finished(job_id: int) -> dict | None:
                job = c.get(f"/api/jobs/{job_id}").json()
                return job if job["status"] in ("succeeded", "failed") else None

            done = {p: wait_for(lambda j=j: finished(j), PATIENCE_S * 3, f"job {j}")
                    for p, j in jobs.items()}
            trials = {p: c.get(f"/api/jobs/{j}/trials").json()["data"] for p, j in jobs.items()}
            old_trial = c.get(f"/api/trials/{trials['white-on-black'][0]['id']}").json()
            new_trial = c.get(f"/api/trials/{trials['auto'][0]['id']}").json()
    finally:
        stop(worker)
    log = (tmp_path / "worker.log").read_text()[-3000:]
    assert all(j["status"] == "succeeded" for j in done.values()), log
    old, new = trials["white-on-black"][0], trials["auto"][0]
    assert old["status"] == "refused" and old["success"] is False
    assert "touches the image" in old["refusal"] or "flat fabric" in old["refusal"]
    assert old["operations"] == 0 and old_trial["steps"] == []
    assert old["appearance"]["set"] == new["appearance"]["set"] == "wood-floor"
    assert old["appearance"]["table_texture"] == "wood"
    assert new["status"] == "done" and new["refusal"] is None and new["operations"] == 1
    step = new_trial["steps"][0]
    assert step["outline"] and len(step["outline"][0]) >= 4
    xs = [p[0] for poly in step["outline"] for p in poly]
    assert 0 < min(xs) < max(xs) < 255  # the cloth, not the whole floor
