"""`flatcell bench soak`: nothing dies, nothing is lost, under mixed load and kill -9.

On each database (SQLite, then a throwaway PostgreSQL), for FLATCELL_BENCH_SOAK_S seconds:

- the API (`flatcell serve`) on 127.0.0.1, killed -9 FLATCELL_BENCH_SOAK_KILLS times and
  started again on the same port, as a process manager would;
- one worker under `flatcell up`'s supervisor (cli/supervise.py), killed -9 as often: the
  supervisor must start it again, and its jobs are taken over when their lease lapses;
- 20 labellers (next → look 1–4 s → submit), 5 REST clients (small flatten and generate jobs
  with an Idempotency-Key, sent again after a refused connection, followed to their end),
  an uploader mixing good images with hostile files (a 6000×6000 1-bit PNG of 15 kB, a header
  claiming 40,000² pixels, a truncated PNG, text named .png, an unauthenticated 64 MB
  multipart body), and `flatcell synth-images` importing batches beside it all.

``--quick`` (a smoke run): 60 s on SQLite, one kill of each, and a smaller crowd beside them:
5 labellers, one REST client, `flatcell synth-images` batches of 25; the 64 MB upload is sent
again after a refused or cut connection until it is answered (``QUICK_MIX``).

Then it checks the database: every label the API acknowledged is stored, every job accepted is
finished (failed ones with a reason), every worker is alive; and it counts the answers: a 5xx
is an error, a refused connection while the API is down is not (the clients retry). The API's
resident memory is sampled twice a second; its peak over every life is reported.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import psutil  # type: ignore[import-untyped]  # locust's, pinned in requirements.lock
from sqlalchemy import func, select

from bench.fixtures import seed_deployment
from bench.server import free_port, wait_healthy
from cli.supervise import WorkerSupervisor
from flatcell.config import Settings
from flatcell.db.models import Annotation, Image, Job, JobStatus, WorkerRow, utcnow
from flatcell.db.session import Database
from flatcell.images import encode_png
from flatcell.synth import synth_fabric

LOOK_S = (1.0, 4.0)
LABELS_PER_IMAGE = 3
JOB_GRACE_S = 600.0  # after the load stops: jobs still queued or running get this long
TIMEOUT = httpx.Timeout(30.0, connect=2.0)


@dataclass(frozen=True)
class Mix:
    """Who loads the deployment beside the kills."""

    labellers: int
    clients: int
    ingest_batch: int  # images per `flatcell synth-images` run
    # The 64 MB probe sent again after a refused or cut connection (the API killed under it)
    # until it is answered: a short run sends it once or twice, a kill may take both.
    resend_probe: bool = False


MIX = Mix(labellers=20, clients=5, ingest_batch=100)
QUICK_MIX = Mix(labellers=5, clients=1, ingest_batch=25, resend_probe=True)


@dataclass
class Tally:
    """What the users saw, shared by their threads."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    statuses: Counter[str] = field(default_factory=Counter)  # "POST /api/jobs 202"
    refused: int = 0  # connections refused or cut while the API was down
    server_errors: list[str] = field(default_factory=list)
    acknowledged: set[int] = field(default_factory=set)  # annotation ids answered 201
    jobs: set[int] = field(default_factory=set)  # job ids answered 202/200
    uploads: Counter[str] = field(default_factory=Counter)  # hostile kind → status

    def saw(self, what: str, r: httpx.Response) -> None:
        with self.lock:
            self.statuses[f"{what} {r.status_code}"] += 1
            if r.status_code >= 500:
                self.server_errors.append(f"{what} {r.status_code}: {r.text[:200]}")


class Api:
    """`flatcell serve` on one fixed port, restartable after a kill -9; RSS sampled."""

    def __init__(self, data: Path, env: dict[str, str]) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.env = {**env, "FLATCELL_API_HOST": "127.0.0.1", "FLATCELL_API_PORT": str(self.port)}
        self.log_path = data / "api.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self.peak_rss = 0
        self.lives = 0
        self.down_s: list[float] = []
        self._stop = threading.Event()
        self._sampler = threading.Thread(target=self._sample, daemon=True)

    def start(self) -> None:
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "cli", "serve"], env=self.env,
                                         stdout=subprocess.DEVNULL, stderr=log)
        self.lives += 1
        wait_healthy(self.base, self.proc, self.log_path, 120)
        if not self._sampler.is_alive():
            self._sampler.start()

    def _sample(self) -> None:
        while not self._stop.wait(0.5):
            proc = self.proc
            if proc is None:
                continue
            with contextlib.suppress(psutil.Error):  # between a kill and its restart
                self.peak_rss = max(self.peak_rss, psutil.Process(proc.pid).memory_info().rss)

    def kill_and_restart(self) -> None:
        assert self.proc is not None
        t0 = time.monotonic()
        os.kill(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self.start()
        self.down_s.append(round(time.monotonic() - t0, 2))

    def stop(self) -> None:
        self._stop.set()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _request(c: httpx.Client, tally: Tally, stop: threading.Event, method: str, url: str,
             what: str, *, retry: bool = True, **kw: Any) -> httpx.Response | None:
    """One request; a refused or cut connection (the API is down) is tried again while
    ``retry`` and the run lasts. Returns None if it never got an answer."""
    while True:
        try:
            r = c.request(method, url, **kw)
        except httpx.TransportError:
            with tally.lock:
                tally.refused += 1
            if not retry or stop.is_set():
                return None
            time.sleep(0.5)
            continue
        tally.saw(what, r)
        return r


def labeller(base: str, key: str, tally: Tally, stop: threading.Event, seed: int) -> None:
    rng = random.Random(seed)
    with httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=TIMEOUT) as c:
        while not stop.is_set():
            r = _request(c, tally, stop, "POST", "/api/annotation/next", "next",
                         json={"exclude": []})
            if r is None or r.status_code != 200 or r.json()["task"] is None:
                stop.wait(1.0)
                continue
            task = r.json()["task"]
            cands = task["image"]["candidates"]
            left = [x["id"] for x in cands if x["side"] == "left"]
            right = [x["id"] for x in cands if x["side"] == "right"]
            look = rng.uniform(*LOOK_S)
            stop.wait(look)
            r = _request(c, tally, stop, "POST", "/api/annotation/submit", "submit", retry=False,
                         json={"lease_token": task["lease_token"],
                               "left_candidate_id": rng.choice(left),
                               "right_candidate_id": rng.choice(right),
                               "lead_time_s": round(look, 2)})
            if r is not None and r.status_code == 201:
                with tally.lock:
                    tally.acknowledged.add(int(r.json()["id"]))


def rest_client(base: str, key: str, tally: Tally, stop: threading.Event, seed: int) -> None:
    rng = random.Random(seed)
    with httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=TIMEOUT) as c:
        n = 0
        while not stop.is_set():
            n += 1
            body: dict[str, Any] = (
                {"kind": "flatten", "params": {"policy": "random", "trials": 1, "max_ops": 2,
                                               "seed_start": rng.randrange(10**6)}}
                if n % 2 else {"kind": "generate", "params": {"count": 1,
                                                              "seed_start": rng.randrange(10**6)}})
            # The same key on every try: a job sent again after a cut connection is one job.
            headers = {"Idempotency-Key": uuid.uuid4().hex}
            r = _request(c, tally, stop, "POST", "/api/jobs", "create job", json=body,
                         headers=headers)
            if r is None or r.status_code not in (200, 202):
                stop.wait(2.0)
                continue
            job_id = int(r.json()["id"])
            with tally.lock:
                tally.jobs.add(job_id)
            while not stop.is_set():
                r = _request(c, tally, stop, "GET", f"/api/jobs/{job_id}", "follow job")
                if r is not None and r.status_code == 200 and r.json()["status"] in (
                        "succeeded", "failed", "cancelled"):
                    break
                stop.wait(1.0)
            stop.wait(rng.uniform(1.0, 3.0))


def hostile_files() -> dict[str, tuple[str, bytes]]:
    from tests.pngs import bomb_png, repeated_png  # the tests' hand-written PNGs

    good = encode_png(synth_fabric(0).image)
    return {
        "one_bit_6000px": ("one-bit.png", repeated_png(6000, 6000, ctype=0, depth=1)),
        "bomb_40000px": ("bomb.png", bomb_png(40_000, 40_000)),
        "truncated": ("cut.png", good[: len(good) // 2]),
        "not_an_image": ("notes.png", b"this is not an image\n" * 100),
    }


def uploader(base: str, key: str, tally: Tally, stop: threading.Event, seed: int,
             resend_probe: bool = False) -> None:
    files = hostile_files()
    # The 64 MB anonymous upload first: each uploader sends it whatever the run's length (on a
    # loaded machine a quick run may end within one cycle of the kinds).
    kinds = ["no_key_64mb", *files, "good"]
    n = 0
    with httpx.Client(base_url=base, headers={"X-API-Key": key}, timeout=TIMEOUT) as c, \
            httpx.Client(base_url=base, timeout=TIMEOUT) as anonymous:
        while not stop.is_set():
            kind = kinds[n % len(kinds)]
            n += 1
            if kind == "good":
                name, data = f"good-{seed}-{n}.png", encode_png(synth_fabric(seed * 10**5 + n)
                                                               .image)
            else:
                name, data = files.get(kind, ("", b""))
            if kind == "no_key_64mb":  # refused before its body is read (issue 19.2)
                r = _request(anonymous, tally, stop, "POST", "/api/images", "upload",
                             retry=resend_probe, content=b"x" * (64 << 20),
                             headers={"Content-Type": "multipart/form-data; boundary=x"})
            else:
                r = _request(c, tally, stop, "POST", "/api/images", "upload", retry=False,
                             files=[("files", (name, data, "image/png"))])
            if r is not None:
                with tally.lock:
                    tally.uploads[f"{kind} {r.status_code}"] += 1
            stop.wait(2.0)


def long_ingest(env: dict[str, str], stop: threading.Event, out: dict[str, Any],
                batch: int) -> None:
    """`flatcell synth-images` in batches of ``batch``, one after another, for the whole run."""
    seed, codes, walls = 10**7, [], []
    while not stop.is_set():
        t0 = time.monotonic()
        codes.append(subprocess.run([sys.executable, "-m", "cli", "synth-images", str(batch),
                                     "--seed", str(seed)], env=env, capture_output=True,
                                    timeout=1800).returncode)
        walls.append(round(time.monotonic() - t0, 1))
        seed += batch
    out.update(batches=len(codes), failed_batches=sum(c != 0 for c in codes),
               batch_wall_s=walls)


def _seed_queue(settings: Settings, n_images: int, mix: Mix) -> dict[str, list[str]]:
    return seed_deployment(settings, n_images, {
        "demonstrator": [f"labeller-{i}" for i in range(mix.labellers)],
        "client": [f"client-{i}" for i in range(mix.clients)], "supervisor": ["uploader"]})


def _wait_jobs(db: Database, ids: set[int], grace_s: float) -> None:
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline:
        with db.session() as s:
            open_ = s.scalar(select(func.count(Job.id)).where(
                Job.id.in_(ids), Job.status.in_((JobStatus.queued, JobStatus.running))))
        if not open_:
            return
        time.sleep(1.0)


def run_on(database: str, database_url: str | None, data: Path, duration_s: float,
           kills: int, mix: Mix = MIX) -> dict[str, Any]:
    data.mkdir()
    settings = Settings(data_dir=data, database_url=database_url or "", _env_file=None)
    rate = mix.labellers / (sum(LOOK_S) / 2)
    # What they can label and a fifth more, and 2 more per labeller (40 for the full 20).
    n_images = int(rate * duration_s / LABELS_PER_IMAGE * 1.2) + 2 * mix.labellers
    t0 = time.monotonic()
    keys = _seed_queue(settings, n_images, mix)
    seed_s = time.monotonic() - t0
    env = {**os.environ, "FLATCELL_DATA_DIR": str(data), "MUJOCO_GL": "egl",
           "FLATCELL_LABELS_PER_IMAGE": str(LABELS_PER_IMAGE), "FLATCELL_VIEWER_ENABLED": "false"}
    env.pop("FLATCELL_DATABASE_URL", None)
    if database_url:
        env["FLATCELL_DATABASE_URL"] = database_url
    api = Api(data, env)
    worker_log = (data / "workers.log").open("ab")
    supervisor_says: list[str] = []
    workers = WorkerSupervisor(1, command=[sys.executable, "-m", "cli", "worker", "--lease-s",
                                           "5"], env=env, log=worker_log,
                               say=supervisor_says.append)
    tally, stop = Tally(), threading.Event()
    ingest_out: dict[str, Any] = {}
    db = Database(settings)
    try:
        api.start()
        workers.start()
        threads = [threading.Thread(target=labeller, args=(api.base, k, tally, stop, i))
                   for i, k in enumerate(keys["demonstrator"])]
        threads += [threading.Thread(target=rest_client, args=(api.base, k, tally, stop, i))
                    for i, k in enumerate(keys["client"])]
        threads += [threading.Thread(target=uploader, args=(api.base, keys["supervisor"][0],
                                                            tally, stop, 7, mix.resend_probe)),
                    threading.Thread(target=long_ingest,
                                     args=(env, stop, ingest_out, mix.ingest_batch))]
        for t in threads:
            t.start()
        started = time.monotonic()
        # The kills, spread over the run: API and worker in turn.
        plan = sorted([(duration_s * (2 * i + 1) / (2 * kills + 1), "api") for i in range(kills)]
                      + [(duration_s * (2 * i + 2) / (2 * kills + 1), "worker")
                         for i in range(kills)])
        killed_workers = []
        for at, what in plan:
            stop.wait(max(0.0, started + at - time.monotonic()))
            if what == "api":
                api.kill_and_restart()
            else:
                slot = workers.slots[0]
                if slot.proc is not None and slot.proc.poll() is None:
                    killed_workers.append(slot.proc.pid)
                    os.kill(slot.proc.pid, signal.SIGKILL)
        stop.wait(max(0.0, started + duration_s - time.monotonic()))
        stop.set()
        for t in threads:
            t.join(timeout=1800)
        load_s = time.monotonic() - started
        _wait_jobs(db, tally.jobs, JOB_GRACE_S)
        time.sleep(2.0)  # a heartbeat or two
        with db.session() as s:
            stored = set(s.scalars(select(Annotation.id).where(
                Annotation.id.in_(tally.acknowledged)))) if tally.acknowledged else set()
            rows = list(s.execute(select(Job.id, Job.status, Job.error).where(
                Job.id.in_(tally.jobs)))) if tally.jobs else []
            fresh = s.scalar(select(func.count(WorkerRow.id)).where(
                WorkerRow.heartbeat_at >= utcnow() - dt.timedelta(seconds=15)))
            images = s.scalar(select(func.count(Image.id)))
        status = Counter(r.status.value for r in rows)
        out = {
            "database": database, "load_s": round(load_s, 1), "seed_images": n_images,
            "seed_s": round(seed_s, 1), "images_at_end": images,
            "labels_acknowledged": len(tally.acknowledged),
            "labels_stored_of_acknowledged": len(stored),
            "labels_lost": len(tally.acknowledged - stored),
            "jobs_accepted": len(tally.jobs), "jobs": dict(status),
            "jobs_unfinished": sum(not r.status.finished for r in rows),
            "jobs_failed_without_reason": sum(r.status == JobStatus.failed and not r.error
                                              for r in rows),
            "job_failures": sorted({(r.error or "")[:160] for r in rows
                                    if r.status == JobStatus.failed})[:5],
            "api_kills": len(api.down_s), "api_down_s": api.down_s,
            "api_peak_rss_mb": round(api.peak_rss / 2**20, 1),
            "worker_kills": len(killed_workers), "worker_restarts": workers.restarts,
            "workers_alive": workers.alive(), "workers_heard_from": fresh,
            "supervisor": supervisor_says[-6:],
            "answers": dict(sorted(tally.statuses.items())), "refused_while_down": tally.refused,
            "server_errors": len(tally.server_errors),
            "server_error_samples": tally.server_errors[:5],
            "uploads": dict(sorted(tally.uploads.items())), "long_ingest": ingest_out,
        }
        out["ok"] = (out["labels_lost"] == 0 and out["jobs_unfinished"] == 0
                     and out["jobs_failed_without_reason"] == 0 and out["server_errors"] == 0
                     and out["workers_alive"] == 1 and bool(fresh)
                     and ingest_out.get("failed_batches", 1) == 0
                     and out["worker_restarts"] >= out["worker_kills"])
        return out
    finally:
        stop.set()
        workers.stop()
        api.stop()
        worker_log.close()
        db.dispose()


def run(quick: bool = False) -> dict[str, Any]:
    """FLATCELL_BENCH_SOAK_S: seconds of load per database (60 quick, else 1800);
    FLATCELL_BENCH_SOAK_KILLS: kill -9s of the API and of the worker each (1 quick, else 3);
    FLATCELL_BENCH_SOAK_DATABASES: sqlite and/or postgresql (sqlite quick, else both).
    ``quick`` also loads it with ``QUICK_MIX``, not ``MIX``."""
    duration_s = float(os.environ.get("FLATCELL_BENCH_SOAK_S", 60 if quick else 1800))
    mix = QUICK_MIX if quick else MIX
    kills = int(os.environ.get("FLATCELL_BENCH_SOAK_KILLS", 1 if quick else 3))
    databases = os.environ.get("FLATCELL_BENCH_SOAK_DATABASES",
                               "sqlite" if quick else "sqlite,postgresql").split(",")
    if not set(databases) <= {"sqlite", "postgresql"}:
        raise ValueError(f"FLATCELL_BENCH_SOAK_DATABASES: sqlite and/or postgresql, not "
                         f"{databases}")
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="flatcell-soak-") as tmp:
        root = Path(tmp)
        root.chmod(0o755)  # the PostgreSQL server runs as postgres when we are root
        for name in databases:
            if name == "sqlite":
                results[name] = run_on("sqlite (WAL)", None, root / name, duration_s, kills,
                                       mix)
            else:
                from tests.postgres import postgres_server  # the tests' throwaway server

                with postgres_server(root / "pg") as url:
                    results[name] = run_on("postgresql (throwaway, fsync off)", url,
                                           root / name, duration_s, kills, mix)
    return {"bench": "soak", "duration_s": duration_s, "kills_each": kills,
            "labellers": mix.labellers, "rest_clients": mix.clients,
            "ingest_batch": mix.ingest_batch, "workers": 1, **results,
            "ok": all(r["ok"] for r in results.values())}


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
