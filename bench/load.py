"""A realistic mix against the real server, on SQLite and on PostgreSQL (locust as a library):
20 demonstrators labelling at a person's pace, 10 supervisors with the dashboard's event streams
open, 5 REST clients posting small jobs and following them, one worker running those jobs.

Each database: a fresh data folder (and a throwaway PostgreSQL server), the same images in the
labelling queue, `flatcell serve` and `flatcell worker` as processes of their own, and the users
(bench/load_users.py) in a third. Reports p50/p95 per request kind, counts and errors, then
checks the database: every acknowledged label and every created job stored.

``--quick`` (a smoke run): 10 s on SQLite, with 5 demonstrators, 3 supervisors and one REST
client: every kind of user and request, a smaller crowd.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from sqlalchemy import func, select

from bench.server import api_process, last_lines
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import Annotation, Job, JobStatus
from flatcell.db.session import Database
from flatcell.images import encode_png
from flatcell.ingest import ingest
from flatcell.storage import Store
from flatcell.synth import synth_fabric

USERS = {"demonstrator": 20, "supervisor": 10, "client": 5}
QUICK_USERS = {"demonstrator": 5, "supervisor": 3, "client": 1}
LOOK_MEAN_S = 1.25  # each person looks 0.5–2 s at an image: labels per second, requests aside


@contextmanager
def _worker(settings: Settings) -> Iterator[subprocess.Popen]:
    env = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir), "MUJOCO_GL": "egl",
           "FLATCELL_DATABASE_URL": settings.database_url}
    log = open(settings.data_dir / "worker.log", "w")  # noqa: SIM115 - closed below
    proc = subprocess.Popen([sys.executable, "-m", "cli", "worker"], env=env,
                            stdout=subprocess.DEVNULL, stderr=log)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _warm_up(base: str, key: str, settings: Settings) -> None:
    """Two small jobs through the worker before the clock starts: its simulator is up, and the
    dashboard's stream has jobs to send at connect."""
    with httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=30) as c:
        ids = [c.post("/api/jobs", json={"kind": "generate", "params": {"count": 1,
                                                                         "seed_start": 10**6}})
               .raise_for_status().json()["id"],
               c.post("/api/jobs", json={"kind": "flatten", "params": {
                   "policy": "random", "trials": 1, "max_ops": 1, "seed_start": 10**6}})
               .raise_for_status().json()["id"]]
        deadline = time.monotonic() + 180
        for i in ids:
            while (status := c.get(f"/api/jobs/{i}").json()["status"]) in ("queued", "running"):
                if time.monotonic() > deadline:
                    raise RuntimeError("the worker did not run the warm-up jobs: "
                                       + last_lines(settings.data_dir / "worker.log"))
                time.sleep(0.5)
            if status != "succeeded":
                raise RuntimeError(f"warm-up job {i} {status}: "
                                   + last_lines(settings.data_dir / "worker.log"))


def _figures(raw: dict[str, Any]) -> dict[str, Any]:
    kinds = {}
    for kind in sorted(set(raw["times_ms"]) | set(raw["failures"])):
        ms = np.array(raw["times_ms"].get(kind, []))
        row: dict[str, Any] = {"requests": int(len(ms)) + len(raw["failures"].get(kind, [])),
                               "errors": len(raw["failures"].get(kind, []))}
        if len(ms):
            row |= {"p50_ms": round(float(np.percentile(ms, 50)), 1),
                    "p95_ms": round(float(np.percentile(ms, 95)), 1),
                    "max_ms": round(float(ms.max()), 1)}
        kinds[kind] = row
    turn = np.array(raw["job_turnaround_s"])
    return {
        "wall_s": round(raw["wall_s"], 1), "kinds": kinds,
        "requests": sum(r["requests"] for r in kinds.values()),
        "errors": sum(r["errors"] for r in kinds.values()) + len(raw["exceptions"]),
        "error_samples": {k: v[:3] for k, v in raw["failures"].items() if v},
        "exceptions": raw["exceptions"],
        "sse_events_received": raw["events"],
        "jobs": {"created": raw["jobs_created"], **raw["job_status"],
                 **({"turnaround_p50_s": round(float(np.percentile(turn, 50)), 2),
                     "turnaround_p95_s": round(float(np.percentile(turn, 95)), 2)}
                    if len(turn) else {})},
        "labels_acknowledged": raw["submits_acknowledged"], "next_empty": raw["next_empty"],
    }


def run_on(database: str, database_url: str | None, data: Path, pngs: list[bytes],
           duration_s: float, users: dict[str, int]) -> dict[str, Any]:
    data.mkdir()
    settings = (Settings(data_dir=data, database_url=database_url, _env_file=None)
                if database_url else Settings(data_dir=data, _env_file=None))
    upgrade(settings.database_url)
    db = Database(settings)
    store = Store(data)
    with db.session(write=True) as s:
        for png in pngs:
            ingest(s, store, png, settings, source="synthetic")
        keys = {role: [create_key(s, f"{role}-{i}", role)[1] for i in range(n)]
                for role, n in users.items()}  # one user of the role per key
        warm_key = create_key(s, "bench-warm-up", "client")[1]
    with api_process(data, database_url=database_url) as base, _worker(settings):
        _warm_up(base, warm_key, settings)
        with db.session() as s:
            labels_before = s.scalar(select(func.count(Annotation.id))) or 0
            jobs_before = s.scalar(select(func.count(Job.id))) or 0
        config = data / "load.json"
        config.write_text(json.dumps({"host": base, "keys": keys, "duration_s": duration_s}))
        proc = subprocess.run([sys.executable, "-m", "bench.load_users", str(config)],
                              capture_output=True, text=True, timeout=duration_s + 180)
        if proc.returncode != 0:
            raise RuntimeError(f"the load users failed:\n{proc.stderr[-3000:]}\n"
                               f"{last_lines(data / 'api.log')}")
        raw = json.loads(proc.stdout)
        out = _figures(raw)
        # locust warns when its own process is CPU-bound: its times are then its own delay.
        out["load_generator_cpu_bound"] = raw["cpu_bound"]
        # Jobs still running when the clock stopped finish or not: count only what is stored.
        with db.session() as s:
            out["labels_stored"] = (s.scalar(select(func.count(Annotation.id))) or 0) \
                - labels_before
            out["jobs_stored"] = (s.scalar(select(func.count(Job.id))) or 0) - jobs_before
            failed = s.scalar(select(func.count(Job.id)).where(Job.status == JobStatus.failed))
            out["jobs"]["failed_in_database"] = failed or 0
    db.dispose()
    # A request in flight when the clock stopped may be stored without its answer being read:
    # stored may exceed acknowledged by that much, never fall short of it.
    out["labels_lost"] = max(0, out["labels_acknowledged"] - out["labels_stored"])
    out["jobs_lost"] = max(0, out["jobs"]["created"] - out["jobs_stored"])
    out["errors"] += out["labels_lost"] + out["jobs_lost"] + out["jobs"]["failed_in_database"]
    return {"database": database, **out}


def _postgres(root: Path) -> Any:
    from tests.postgres import postgres_server  # the tests' throwaway server

    return postgres_server(root)


def run(quick: bool = False) -> dict[str, Any]:
    """FLATCELL_BENCH_LOAD_S: seconds per database (10 quick, else 60);
    FLATCELL_BENCH_LOAD_DATABASES: which, in this order (sqlite quick, else sqlite,postgresql)."""
    duration_s = float(os.environ.get("FLATCELL_BENCH_LOAD_S", 10 if quick else 60))
    databases = os.environ.get("FLATCELL_BENCH_LOAD_DATABASES",
                               "sqlite" if quick else "sqlite,postgresql").split(",")
    if not set(databases) <= {"sqlite", "postgresql"}:
        raise ValueError(f"FLATCELL_BENCH_LOAD_DATABASES: sqlite and/or postgresql, not "
                         f"{databases}")
    users = QUICK_USERS if quick else USERS
    # Half as many again as they can label, and 2.5 more per demonstrator (50 for the full 20).
    n_images = (int(users["demonstrator"] / LOOK_MEAN_S * duration_s * 1.5)
                + 5 * users["demonstrator"] // 2)
    pngs = [encode_png(synth_fabric(i).image) for i in range(n_images)]
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="flatcell-load-") as tmp:
        root = Path(tmp)
        root.chmod(0o755)  # the PostgreSQL server runs as postgres when we are root
        for name in databases:
            if name == "sqlite":
                results[name] = run_on("sqlite (WAL)", None, root / name, pngs, duration_s,
                                       users)
            else:
                with _postgres(root / "pg") as url:
                    results[name] = run_on("postgresql (throwaway, fsync off)", url,
                                           root / name, pngs, duration_s, users)
    return {"bench": "load", "duration_s": duration_s, "users": users, "images": n_images,
            "workers": 1, **results,
            "errors": sum(r["errors"] for r in results.values())}
