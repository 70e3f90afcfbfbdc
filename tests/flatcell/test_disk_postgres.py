"""gc, the usage figures and the pg_dump advice on a real PostgreSQL server."""

from __future__ import annotations

import datetime as dt
import shlex
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from flatcell.backup import NotSqlite, backup_sqlite, pg_dump_hint
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import JobStatus, utcnow
from flatcell.db.session import Database
from flatcell.gc import collect, vacuum
from flatcell.storage import Store
from flatcell.usage import database_free_bytes, database_usage, step_state_usage
from tests.disk_helpers import make_job, make_trial, stored


@pytest.fixture
def pg_db(postgres_url: str, tmp_path: Path) -> Iterator[tuple[str, Database]]:
    """A database of its own on the session's server, migrated to head."""
    admin = create_engine(postgres_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text("DROP DATABASE IF EXISTS flatcell_disk"))
        c.execute(text("CREATE DATABASE flatcell_disk"))
    url = make_url(postgres_url).set(database="flatcell_disk").render_as_string(
        hide_password=False)
    upgrade(url)
    db = Database(Settings(data_dir=tmp_path, database_url=url, _env_file=None))  # type: ignore[call-arg]
    yield url, db
    db.dispose()
    with admin.connect() as c:
        c.execute(text("DROP DATABASE flatcell_disk"))
    admin.dispose()


def test_gc_and_usage_on_postgres(pg_db: tuple[str, Database], tmp_path: Path) -> None:
    url, db = pg_db
    store = Store(tmp_path)
    old = utcnow() - dt.timedelta(days=9)
    gone = make_trial(db, store, make_job(db, JobStatus.succeeded, finished_at=old),
                      finished_at=old)
    live = make_trial(db, store, make_job(db, JobStatus.running), status="running",
                      created_at=old)
    assert step_state_usage(db).bytes == gone.state_bytes + live.state_bytes
    assert database_usage(db).bytes > 1_000_000  # pg_database_size
    assert database_free_bytes(db) is None

    report = collect(db, store, dt.timedelta(days=7))
    assert (report.trials, report.step_state_bytes) == (1, gone.state_bytes)
    assert report.replay_bytes == gone.replay_bytes
    assert stored(db, gone.trial_id) == [(False, None)] * 3
    assert all(has and rel for has, rel in stored(db, live.trial_id))
    assert step_state_usage(db).bytes == live.state_bytes
    before, after = vacuum(db)  # a plain VACUUM: allowed beside a running job
    assert before > 0 and after > 0

    with pytest.raises(NotSqlite, match="pg_dump"):
        backup_sqlite(url, tmp_path / "x.db")
    # The advised command works as printed (FILE filled in), and pg_restore reads its output.
    command = pg_dump_hint(url).split(" (")[0].replace("FILE", str(tmp_path / "dump.pgc"))
    subprocess.run(shlex.split(command), check=True, capture_output=True, timeout=300)
    listing = subprocess.run(["pg_restore", "--list", str(tmp_path / "dump.pgc")], check=True,
                             capture_output=True, text=True, timeout=300).stdout
    assert "TABLE public steps" in listing
