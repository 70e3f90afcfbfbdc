"""`flatcell gc` and `flatcell db backup`, run as a user runs them: real subprocesses."""

from __future__ import annotations

import datetime as dt
import json
import os
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flatcell.config import Settings
from flatcell.db.models import JobStatus, utcnow
from flatcell.db.session import Database
from flatcell.storage import Store
from tests.disk_helpers import make_job, make_trial, stored
from tests.flatcell.test_backup import Writer

pytestmark = pytest.mark.heavy


def run(settings: Settings, *args: str, env: dict[str, str] | None = None,
        ) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "FLATCELL_DATA_DIR": str(settings.data_dir), **(env or {})}
    for name in ("FLATCELL_DATABASE_URL", "FLATCELL_RETENTION_DAYS"):
        if name not in (env or {}):
            full.pop(name, None)
    return subprocess.run([sys.executable, "-m", "cli", *args], env=full, capture_output=True,
                          text=True, timeout=600)


def _refused(proc: subprocess.CompletedProcess[str], *words: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    for w in words:
        assert w in proc.stderr, proc.stderr


def test_gc_cli(settings: Settings, db: Database, store: Store) -> None:
    old = utcnow() - dt.timedelta(days=10)
    gone = make_trial(db, store, make_job(db, JobStatus.failed, finished_at=old),
                      status="failed", finished_at=old, steps=2)
    live = make_trial(db, store, make_job(db, JobStatus.running), status="running",
                      created_at=old, steps=2)

    # (every refused age is tests/flatcell/test_gc.py's: one shows how the command says it)
    _refused(run(settings, "gc", "--older-than", "7"), "--older-than", "'7'", "a number and a unit",
             "7d")
    # The default retention (30 days) keeps a 10-day-old trial; the setting changes it.
    assert json.loads(run(settings, "gc", "--dry-run", "--json").stdout)["trials"] == 0
    dry = run(settings, "gc", "--dry-run", env={"FLATCELL_RETENTION_DAYS": "7"})
    assert dry.returncode == 0 and dry.stdout.startswith("would free")
    assert "2 step states" in dry.stdout and "2 replay files" in dry.stdout
    assert all(has for has, _ in stored(db, gone.trial_id))

    out = run(settings, "gc", "--older-than", "7d", "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert (report["trials"], report["step_states"], report["replay_files"]) == (1, 2, 2)
    assert report["bytes_freed"] == gone.state_bytes + gone.replay_bytes
    assert report["dry_run"] is False and report["older_than_s"] == 7 * 86400
    assert stored(db, gone.trial_id) == [(False, None)] * 2
    assert all(has and rel for has, rel in stored(db, live.trial_id))
    assert all(p.exists() for p in live.replay_paths)
    _refused(run(settings, "gc", "--dry-run", "--vacuum"), "drop one of them")
    _refused(run(settings, "gc", "--vacuum"), "1 job(s) running", "vacuum when no job runs")
    human = run(settings, "gc", "--older-than", "1h")
    assert human.returncode == 0 and human.stdout.startswith("freed 0 B")

    missing = settings.data_dir.parent / "nowhere"
    _refused(run(settings, "gc", env={"FLATCELL_DATA_DIR": str(missing)}),
             "no database at", "flatcell db upgrade")
    assert not missing.exists()


def test_db_backup_cli(settings: Settings, db: Database, tmp_path: Path) -> None:
    target = tmp_path / "backup.db"
    with Writer(db) as writer:
        while writer.committed < 10:
            time.sleep(0.005)
        before = writer.committed
        out = run(settings, "db", "backup", str(target), "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["integrity"] == "ok" and report["target"] == str(target)
    con = sqlite3.connect(target)
    assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    names = [r[0] for r in con.execute(
        "SELECT name FROM seed_lists WHERE name LIKE 'w%' ORDER BY name")]
    con.close()
    assert len(names) >= before and names == [f"w{i:06d}" for i in range(len(names))]

    _refused(run(settings, "db", "backup", str(target)), "already exists", "--force")
    forced = run(settings, "db", "backup", str(target), "--force")
    assert forced.returncode == 0 and "integrity ok" in forced.stderr
    _refused(run(settings, "db", "backup", str(tmp_path / "no" / "b.db")), "does not exist")
    pg = run(settings, "db", "backup", str(tmp_path / "pg.db"),
             env={"FLATCELL_DATABASE_URL": "postgresql+psycopg://me:pw@db.lab:5432/flatcell"})
    _refused(pg, "PostgreSQL", "pg_dump --format=custom",
             "postgresql://me@db.lab:5432/flatcell")
    assert "pw@" not in pg.stderr and not (tmp_path / "pg.db").exists()
    _refused(run(settings, "db", "backup"), "Missing argument")
