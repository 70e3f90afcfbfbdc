"""`flatcell.backup`: a consistent copy of the live SQLite database while a writer commits."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select

from flatcell.backup import NotSqlite, backup_sqlite, pg_dump_hint, sqlite_path
from flatcell.config import Settings
from flatcell.db.models import SeedList
from flatcell.db.session import Database
from flatcell.errors import Conflict, InvalidInput


class Writer:
    """Commits one numbered row after another (w000000, w000001, …) until stopped."""

    def __init__(self, db: Database) -> None:
        self.db = db
        self.committed = 0
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        try:
            while not self.stop.is_set():
                with self.db.session(write=True) as s:
                    s.add(SeedList(name=f"w{self.committed:06d}", seeds=list(range(200))))
                self.committed += 1  # after the commit returned
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc

    def __enter__(self) -> Writer:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join(timeout=30)
        assert self.error is None, self.error


def _fill(db: Database, mib: int) -> None:
    """Bulk, so that the copy takes long enough for writes to land during it."""
    with db.session(write=True) as s:
        for i in range(mib):
            s.add(SeedList(name=f"bulk{i}", seeds=list(range(10**6, 10**6 + 120_000))))


def _written(path: Path) -> list[str]:
    con = sqlite3.connect(path)
    try:
        assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        assert con.execute("PRAGMA journal_mode").fetchone() == ("delete",)
        return [r[0] for r in con.execute(
            "SELECT name FROM seed_lists WHERE name LIKE 'w%' ORDER BY name")]
    finally:
        con.close()


def test_backup_during_writes_is_consistent(settings: Settings, db: Database,
                                            tmp_path: Path) -> None:
    _fill(db, 12)
    with Writer(db) as writer:
        while writer.committed < 20:
            time.sleep(0.005)
        before = writer.committed  # committed before the backup started
        report = backup_sqlite(settings.database_url, tmp_path / "copy.db")
        during = writer.committed - before
        # The writer went on during the copy (WAL: a reader does not block writers); the copy
        # takes ~0.2 s here, the writer commits every few milliseconds.
        assert during > 0
    names = _written(tmp_path / "copy.db")
    # A snapshot of one commit: every row committed before it, in order, with no gap.
    assert len(names) >= before
    assert names == [f"w{i:06d}" for i in range(len(names))]
    assert report.integrity == "ok" and report.bytes == (tmp_path / "copy.db").stat().st_size
    assert report.pages > 0
    with db.session() as s:
        assert s.scalar(select(func.count()).select_from(SeedList)) >= len(names) + 12
    # The copy is a database flatcell opens as it is.
    copy = Database(Settings(data_dir=tmp_path, database_url=f"sqlite:///{tmp_path / 'copy.db'}",
                             _env_file=None))  # type: ignore[call-arg]
    with copy.session() as s:
        assert s.get(SeedList, "bulk0") is not None
    copy.dispose()
    assert not list(tmp_path.glob(".copy.db.*"))  # no temporary file left


def test_backup_refusals(settings: Settings, db: Database, tmp_path: Path) -> None:
    target = tmp_path / "b.db"
    backup_sqlite(settings.database_url, target)
    with pytest.raises(Conflict, match="already exists"):
        backup_sqlite(settings.database_url, target)
    backup_sqlite(settings.database_url, target, overwrite=True)
    with pytest.raises(InvalidInput, match="is the database itself"):
        backup_sqlite(settings.database_url, sqlite_path(settings.database_url), overwrite=True)
    with pytest.raises(InvalidInput, match="is a folder"):
        backup_sqlite(settings.database_url, tmp_path)
    with pytest.raises(InvalidInput, match="does not exist"):
        backup_sqlite(settings.database_url, tmp_path / "no" / "b.db")
    with pytest.raises(InvalidInput, match="no database at"):
        backup_sqlite(f"sqlite:///{tmp_path / 'absent.db'}", tmp_path / "c.db")
    assert not (tmp_path / "absent.db").exists()  # not created by trying
    with pytest.raises(InvalidInput, match="in memory"):
        backup_sqlite("sqlite://", tmp_path / "d.db")
    with pytest.raises(NotSqlite, match="pg_dump") as exc:
        backup_sqlite("postgresql+psycopg://me:s3cret@db.lab:5432/flatcell", tmp_path / "e.db")
    assert "s3cret" not in exc.value.message
    assert "'postgresql://me@db.lab:5432/flatcell'" in exc.value.message
    with pytest.raises(NotSqlite, match="own backup tool"):
        backup_sqlite("mysql://me@db/flatcell", tmp_path / "f.db")


def test_pg_dump_hint() -> None:
    hint = pg_dump_hint("postgresql+psycopg://postgres@127.0.0.1:5433/flatcell")
    assert hint.startswith(
        "pg_dump --format=custom --file=FILE 'postgresql://postgres@127.0.0.1:5433/flatcell'")
