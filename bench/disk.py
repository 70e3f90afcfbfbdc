"""`flatcell bench disk`: retention, backup and the usage walk on a synthetic deployment.

Trials × steps as a worker leaves them (a 10 kB snapshot and a 35 kB replay record per step,
one job in ten still running), in a throwaway data dir: the figures of `flatcell gc` (dry run
and real), `flatcell db backup` beside a writer that commits all along, `--vacuum`, and how many
files a second the /api/stats walk counts.
"""

from __future__ import annotations

import datetime as dt
import os
import sqlite3
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from sqlalchemy import update

from flatcell.backup import backup_sqlite
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import Job, JobStatus, SeedList, Step, Trial, utcnow
from flatcell.db.session import Database
from flatcell.gc import collect, vacuum
from flatcell.storage import Store
from flatcell.usage import dir_usage, measure

STATE_BYTES, REPLAY_BYTES = 10_000, 35_000


def _fill(db: Database, store: Store, trials: int, steps: int) -> None:
    old = utcnow() - dt.timedelta(days=40)
    state, replay = os.urandom(STATE_BYTES), os.urandom(REPLAY_BYTES)
    with db.session(write=True) as s:
        jobs = [Job(kind="flatten", params={}, request_hash="0" * 64,
                    status=JobStatus.running if j == 0 else JobStatus.succeeded,
                    finished_at=None if j == 0 else old) for j in range(10)]
        s.add_all(jobs)
        s.flush()
        for t in range(trials):
            job = jobs[t % 10]
            trial = Trial(job_id=job.id, index=t, policy="random", policy_version="1",
                          fabric="I", tier="buckles", seed=t, initial_coverage=0.5,
                          status="running" if job.status == JobStatus.running else "done",
                          finished_at=old, created_at=old)
            s.add(trial)
            s.flush()
            for k in range(steps):
                rel = Store.replay_rel(trial.id, k)
                path = store.path(rel)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(replay)
                s.add(Step(trial_id=trial.id, index=k, status="ok", before_sha="0" * 64,
                           coverage_before=0.5, action_px=[1, 2, 3, 4], state=state,
                           replay_file=rel))


def _backup_beside_writer(db: Database, url: str, target: Path) -> dict[str, Any]:
    committed, stop = [0], threading.Event()

    def write() -> None:
        while not stop.is_set():
            with db.session(write=True) as s:
                s.add(SeedList(name=f"w{committed[0]:07d}", seeds=[1, 2, 3]))
            committed[0] += 1

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    while committed[0] < 20:
        time.sleep(0.005)
    before = committed[0]
    report = backup_sqlite(url, target, overwrite=True)
    during = committed[0] - before
    stop.set()
    thread.join(timeout=30)
    con = sqlite3.connect(target)
    held = con.execute("SELECT count(*) FROM seed_lists WHERE name LIKE 'w%'").fetchone()[0]
    con.close()
    return {"backup_s": report.seconds, "backup_mb": round(report.bytes / 1e6, 1),
            "backup_integrity": report.integrity, "commits_before_backup": before,
            "commits_during_backup": during, "rows_in_backup": held}


def run(*, quick: bool = False) -> dict[str, Any]:
    trials, steps = (100, 5) if quick else (1000, 10)
    with tempfile.TemporaryDirectory(prefix="flatcell-bench-disk-") as tmp:
        root = Path(tmp) / "data"
        root.mkdir()
        settings = Settings(data_dir=root, _env_file=None)
        upgrade(settings.database_url)
        db = Database(settings)
        store = Store(root)
        try:
            started = time.perf_counter()
            _fill(db, store, trials, steps)
            fill_s = time.perf_counter() - started
            usage = measure(db, store)
            backup = _backup_beside_writer(db, settings.database_url, Path(tmp) / "backup.db")
            dry = collect(db, store, dt.timedelta(days=7), dry_run=True)
            real = collect(db, store, dt.timedelta(days=7))
            left = measure(db, store)
            with db.session(write=True) as s:  # vacuum is refused while a job runs
                s.execute(update(Job).where(Job.status == JobStatus.running)
                          .values(status=JobStatus.succeeded))
            started = time.perf_counter()
            db_before, db_after = vacuum(db)
            vacuum_s = time.perf_counter() - started
            many = root / "walk"
            for i in range(20_000 if quick else 200_000):
                d = many / f"{i % 256:02x}"
                if i < 256:
                    d.mkdir(parents=True)
                (d / f"{i}.png").write_bytes(b"x")
            started = time.perf_counter()
            walked = dir_usage(many)
            walk_s = time.perf_counter() - started
        finally:
            db.dispose()
    return {
        "trials": trials, "steps_per_trial": steps, "fill_s": round(fill_s, 2),
        "usage_replays_mb": round(usage["kinds"]["replays"]["bytes"] / 1e6, 1),
        "usage_step_states_mb": round(usage["kinds"]["step_states"]["bytes"] / 1e6, 1),
        "usage_walk_s": usage["seconds"],
        **backup,
        "gc_dry_run_s": dry.seconds, "gc_s": real.seconds, "gc_trials": real.trials,
        "gc_step_states": real.step_states, "gc_replay_files": real.replay_files,
        "gc_freed_mb": round(real.bytes_freed / 1e6, 1),
        "left_replay_files": left["kinds"]["replays"]["files"],
        "left_step_states": left["kinds"]["step_states"]["files"],
        "vacuum_s": round(vacuum_s, 3), "db_mb_before_vacuum": round(db_before / 1e6, 1),
        "db_mb_after_vacuum": round(db_after / 1e6, 1),
        "walk_files": walked.files, "walk_s": round(walk_s, 3),
        "walk_files_per_s": round(walked.files / walk_s) if walk_s else None,
    }
