"""The job queue on SQLite: claims per second and claim latency with 1, 2 and 4 workers
(processes doing nothing but claim → finish), and flatten trials per hour with the random
policy on 1 vs 2 real workers."""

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
from flatcell.db.models import JobStatus
from flatcell.db.session import Database
from flatcell.jobs import service


def _fresh(root: Path, name: str) -> Settings:
    data = root / name
    data.mkdir()
    settings = Settings(data_dir=data, _env_file=None)
    upgrade(settings.database_url)
    return settings


def _queue(settings: Settings, kind: str, params: list[dict]) -> None:
    db = Database(settings)
    with db.session(write=True) as s:
        for p in params:
            service.create_job(s, kind, p, created_by=None)
    db.dispose()


def claim_loop(data_dir: str, start_at: float, database_url: str | None = None) -> None:
    """Child process: from start_at (epoch s), claim and finish jobs until none is left (a
    shard also checks whether it ends its job); print the claim and finish latencies and the
    loop's own start and end (JSON), so start-up is not counted."""
    # an empty database_url is the data dir's SQLite file
    settings = Settings(data_dir=Path(data_dir), database_url=database_url or "", _env_file=None)
    db = Database(settings)
    wid = f"bench-{os.getpid()}"
    lat, finishes = [], []
    time.sleep(max(0.0, start_at - time.time()))
    t_start = time.time()
    while True:
        t = time.perf_counter()
        with db.session(write=True) as s:
            job = service.claim(s, wid, lease_s=30)
            job_id, shard = (job.id, job.parent_id is not None) if job else (None, False)
        lat.append(time.perf_counter() - t)
        if job_id is None:
            break
        t = time.perf_counter()
        with db.session(write=True) as s:
            service.finish(s, job_id, wid, JobStatus.succeeded)
            if shard:
                service.finish_parent(s, job_id)
        finishes.append(time.perf_counter() - t)
    print(json.dumps({"lat": lat[:-1], "finishes": finishes, "start": t_start,
                      "end": time.time()}))
    db.dispose()


def _claims(root: Path, workers: int, jobs: int) -> dict[str, Any]:
    settings = _fresh(root, f"claims{workers}")
    _queue(settings, "generate", [{"count": 1, "seed_start": i} for i in range(jobs)])
    start_at = time.time() + 3.0  # every child has imported and connected by then
    code = (f"from bench.queue import claim_loop; "
            f"claim_loop({str(settings.data_dir)!r}, {start_at!r})")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
             for _ in range(workers)]
    outs = [json.loads(p.communicate(timeout=600)[0]) for p in procs]
    wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    lat = np.array([x for o in outs for x in o["lat"]]) * 1000
    return {"workers": workers, "jobs": int(len(lat)), "claims_per_s": round(len(lat) / wall, 1),
            "p50_claim_ms": round(float(np.percentile(lat, 50)), 2),
            "p95_claim_ms": round(float(np.percentile(lat, 95)), 2),
            "per_worker": [len(o["lat"]) for o in outs]}


def _flatten(root: Path, workers: int, jobs: int, trials_per_job: int) -> dict[str, Any]:
    settings = _fresh(root, f"flatten{workers}")
    _queue(settings, "flatten", [{"policy": "random", "trials": trials_per_job, "max_ops": 3,
                                  "seed_start": 100 * i} for i in range(jobs)])
    env = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir), "MUJOCO_GL": "egl"}
    env.pop("FLATCELL_DATABASE_URL", None)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-m", "cli", "worker", "--once"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for _ in range(workers)]
    for p in procs:
        p.wait(timeout=1800)
    wall = time.perf_counter() - t0
    trials = jobs * trials_per_job
    return {"workers": workers, "trials": trials, "wall_s": round(wall, 1),
            "trials_per_hour": round(trials / wall * 3600)}


def run(quick: bool = False) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="flatcell-queue-") as tmp:
        root = Path(tmp)
        claims = [_claims(root, w, 40 if quick else 400) for w in (1, 2, 4)]
        jobs = 2 if quick else 4
        one = _flatten(root, 1, jobs, 1 if quick else 3)
        two = _flatten(root, 2, jobs, 1 if quick else 3)
    return {"bench": "queue", "database": "sqlite (WAL)", "claims": claims,
            "flatten_random": {"one_worker": one, "two_workers": two,
                               "speedup": round(two["trials_per_hour"] / one["trials_per_hour"], 2),
                               "note": "each worker starts its own simulator (~3 s) "
                                       "inside the wall time"}}
