"""One job over many workers, on a throwaway PostgreSQL: an evaluate job sharded over 1 and 2
real workers (wall time from the job's creation to its end, each worker's simulator start-up
included), and the queue alone with many worker processes claiming no-op shards of one job
(claim → finish, the parent's row lock included)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import Job
from flatcell.db.session import Database
from flatcell.jobs import service


def _settings(data: Path, url: str) -> Settings:
    data.mkdir(parents=True, exist_ok=True)
    return Settings(data_dir=data, database_url=url, viewer_enabled=False, _env_file=None)


def _evaluate(settings: Settings, workers: int, seeds: int, shard: int) -> dict[str, Any]:
    db = Database(settings)
    with db.session(write=True) as s:
        job = service.create_job(s, "evaluate", {"policies": ["random"], "seed_list": "table2",
                                                 "seeds": seeds, "max_ops": 2},
                                 created_by=None, shard_trials=shard)[0]
        job_id, shards = job.id, job.shards
    env = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir), "MUJOCO_GL": "egl",
           "FLATCELL_DATABASE_URL": settings.database_url, "FLATCELL_VIEWER_ENABLED": "false"}
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-m", "cli", "worker", "--once"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for _ in range(workers)]
    for p in procs:
        p.wait(timeout=3600)
    wall = time.perf_counter() - t0
    with db.session() as s:
        done = s.get(Job, job_id)
        assert done is not None
        status, rows = done.status.value, (done.result or {}).get("rows", [])
    db.dispose()
    return {"workers": workers, "trials": seeds, "shards": shards, "status": status,
            "wall_s": round(wall, 1), "trials_per_hour": round(seeds / wall * 3600),
            "table2_trials": rows[0]["trials"] if rows else 0}


def _queue(settings: Settings, workers: int, shards: int) -> dict[str, Any]:
    db = Database(settings)
    with db.session(write=True) as s:
        parent = service.create_job(s, "flatten", {"policy": "random", "trials": shards,
                                                   "max_ops": 1}, created_by=None,
                                    shard_trials=1)[0]
        parent_id = parent.id
    start_at = time.time() + 8.0  # every child has imported and connected by then
    code = (f"from bench.queue import claim_loop; claim_loop({str(settings.data_dir)!r}, "
            f"{start_at!r}, {settings.database_url!r})")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
             for _ in range(workers)]
    outs = [json.loads(p.communicate(timeout=600)[0]) for p in procs]
    wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    claims = np.array([x for o in outs for x in o["lat"]]) * 1000
    finishes = np.array([x for o in outs for x in o["finishes"]]) * 1000
    with db.session() as s:
        status = s.get(Job, parent_id).status.value  # type: ignore[union-attr]
    db.dispose()
    return {"workers": workers, "shards": int(len(claims)), "job_status": status,
            "claims_per_s": round(len(claims) / wall, 1),
            "p50_claim_ms": round(float(np.percentile(claims, 50)), 2),
            "p95_claim_ms": round(float(np.percentile(claims, 95)), 2),
            "p95_finish_ms": round(float(np.percentile(finishes, 95)), 2),
            "busiest_worker": max(len(o["lat"]) for o in outs),
            "idlest_worker": min(len(o["lat"]) for o in outs)}


def run(quick: bool = False) -> dict[str, Any]:
    from tests.postgres import postgres_server  # the tests' throwaway server

    with tempfile.TemporaryDirectory(prefix="flatcell-scale-") as tmp:
        root = Path(tmp)
        root.chmod(0o755)
        with postgres_server(root / "pg") as url:
            upgrade(url)
            seeds, shard = (4, 1) if quick else (20, 2)
            # Each run its own data dir: a warm library of settled starts would favour the second.
            one = _evaluate(_settings(root / "data1", url), 1, seeds, shard)
            two = _evaluate(_settings(root / "data2", url), 2, seeds, shard)
            queue = _queue(_settings(root / "data3", url), 8 if quick else 32,
                           64 if quick else 960)
    return {"bench": "scale", "database": "postgresql (throwaway, fsync off)",
            "evaluate_sharded": {"one_worker": one, "two_workers": two,
                                 "speedup": round(one["wall_s"] / two["wall_s"], 2),
                                 "note": "random policy, ≤2 operations per trial; each worker "
                                         "starts its own simulator inside the wall time"},
            "queue_noop_shards": queue}
