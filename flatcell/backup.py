"""A consistent copy of a live SQLite database (SQLite's online backup API).

The copy is taken in one step (``pages=-1``): a single read transaction over the source, so it
is the database as of one commit, while workers and the API keep writing (WAL lets writers go
on beside a reader). A stepwise copy would restart on every write by another connection and
might never finish under load. The copy is written beside the target, checked with
``PRAGMA integrity_check``, switched from WAL to a rollback journal (one self-contained file)
and renamed into place, so a failed backup leaves no half file behind.

PostgreSQL has its own tool for this: pg_dump (see :func:`pg_dump_hint`).
"""

from __future__ import annotations

import os
import sqlite3
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError

from flatcell.errors import Conflict, InvalidInput


class NotSqlite(InvalidInput):
    """The database is not SQLite: the backup is another tool's job (the message says which)."""


@dataclass
class BackupReport:
    source: str
    target: str
    bytes: int
    pages: int
    seconds: float
    integrity: str

    def as_dict(self) -> dict:
        return asdict(self)


def pg_dump_hint(url: str) -> str:
    """The pg_dump command for a PostgreSQL SQLAlchemy URL, the password left out."""
    parsed = make_url(url)
    # URL.set ignores password=None; URL is a named tuple, so _replace clears it.
    plain = parsed._replace(drivername="postgresql", password=None)
    return (f"pg_dump --format=custom --file=FILE '{plain.render_as_string(hide_password=False)}'"
            " (set PGPASSWORD or use ~/.pgpass for the password; restore with pg_restore)")


def sqlite_path(url: str) -> Path:
    """The SQLite file a database URL names; NotSqlite for any other database."""
    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise InvalidInput(f"the database URL is not valid: {exc}") from None
    backend = parsed.get_backend_name()
    if backend == "postgresql":
        raise NotSqlite(f"flatcell db backup copies SQLite databases; this one is PostgreSQL. "
                        f"Use {pg_dump_hint(url)}")
    if backend != "sqlite":
        raise NotSqlite(f"flatcell db backup copies SQLite databases; this one is {backend}: "
                        "use that database's own backup tool")
    if not parsed.database or parsed.database == ":memory:":
        raise InvalidInput("the database is in memory: there is no file to back up")
    return Path(parsed.database)


def backup_sqlite(url: str, target: Path, *, overwrite: bool = False) -> BackupReport:
    """Copy the live SQLite database at ``url`` to ``target`` (a new file unless overwrite)."""
    source = sqlite_path(url)
    if not source.is_file():
        raise InvalidInput(f"there is no database at {source}")
    if target.is_dir():
        raise InvalidInput(f"{target} is a folder; give the backup's file name")
    if target.exists():
        if not overwrite:
            raise Conflict(f"{target} already exists (--force replaces it)")
        if target.resolve() == source.resolve():
            raise InvalidInput(f"{target} is the database itself")
    if not target.parent.is_dir():
        raise InvalidInput(f"the folder {target.parent} does not exist")
    started = time.perf_counter()
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        # Open the source read-write (a reader of a WAL database needs its -shm), never create.
        src = sqlite3.connect(f"{source.resolve().as_uri()}?mode=rw", uri=True, timeout=30)
        dst = sqlite3.connect(tmp)
        try:
            src.backup(dst, pages=-1)
            pages = dst.execute("PRAGMA page_count").fetchone()[0]
            dst.execute("PRAGMA journal_mode=DELETE")
            integrity = "; ".join(r[0] for r in dst.execute("PRAGMA integrity_check"))
        finally:
            dst.close()
            src.close()
        if integrity != "ok":
            raise InvalidInput(f"the copy failed its integrity check: {integrity[:500]}")
        os.replace(tmp, target)
    except sqlite3.DatabaseError as exc:
        raise InvalidInput(f"could not back up {source}: {exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return BackupReport(source=str(source), target=str(target), bytes=target.stat().st_size,
                        pages=int(pages), seconds=round(time.perf_counter() - started, 3),
                        integrity=integrity)
