"""Disk usage per kind of artefact: the folders of the Store, the database, step snapshots.

A walk of the data dir stats every file, so it is not done per request: :class:`UsageCache`
keeps the last figures for ``ttl_s`` seconds, one walk at a time; once figures exist, a stale
read returns them at once and refreshes them in a background thread (``stale`` says so).
``ttl_s`` 0 walks on every call.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from sqlalchemy import func, select, text
from sqlalchemy.engine import make_url

from flatcell.db.models import Step, utcnow
from flatcell.db.session import Database
from flatcell.storage import Store

log = logging.getLogger("flatcell.usage")


@dataclass
class Usage:
    files: int = 0
    bytes: int = 0


def dir_usage(root: Path) -> Usage:
    """Files under root (not following links) and their sizes; a missing folder is empty."""
    usage = Usage()
    stack = [root]
    while stack:
        try:
            it = os.scandir(stack.pop())
        except (FileNotFoundError, NotADirectoryError):
            continue
        with it:
            for entry in it:
                try:
                    if entry.is_dir(follow_symlinks=False):
                        stack.append(Path(entry.path))
                    else:
                        usage.files += 1
                        usage.bytes += entry.stat(follow_symlinks=False).st_size
                except FileNotFoundError:  # removed while we looked
                    continue
    return usage


def store_folders(store: Store) -> dict[str, Path]:
    return {
        "images": store.images,
        "originals": store.originals,
        "step_images": store.steps,
        "replays": store.root / "replays",
        "checkpoints": store.root / "checkpoints",
        "sim_library": store.sim_library,
    }


def database_usage(db: Database) -> Usage:
    """The database's size on disk: SQLite's file with its -wal and -shm, or PostgreSQL's
    pg_database_size (files: 0 there); other backends report 0."""
    url = make_url(db.url)
    backend = url.get_backend_name()
    if backend == "sqlite":
        usage = Usage()
        if url.database and url.database != ":memory:":
            for suffix in ("", "-wal", "-shm"):
                try:
                    usage.bytes += os.stat(url.database + suffix).st_size
                    usage.files += 1
                except FileNotFoundError:
                    continue
        return usage
    if backend == "postgresql":
        with db.session() as s:
            return Usage(bytes=int(s.scalar(text("SELECT pg_database_size(current_database())"))
                                   or 0))
    return Usage()


def database_free_bytes(db: Database) -> int | None:
    """SQLite: the bytes of free pages inside the file (what `flatcell gc` freed and new rows
    will reuse; `flatcell gc --vacuum` gives them back to the disk). None elsewhere."""
    if db.engine.dialect.name != "sqlite":
        return None
    with db.session() as s:
        free = s.scalar(text("PRAGMA freelist_count")) or 0
        page = s.scalar(text("PRAGMA page_size")) or 0
    return int(free) * int(page)


def step_state_usage(db: Database) -> Usage:
    """Stored step snapshots (Step.state): how many, and their bytes inside the database."""
    with db.session() as s:
        count, size = s.execute(select(
            func.count(Step.state), func.coalesce(func.sum(func.length(Step.state)), 0))).one()
    return Usage(files=int(count), bytes=int(size))


def measure(db: Database, store: Store) -> dict:
    started = time.perf_counter()
    kinds = {name: dir_usage(path) for name, path in store_folders(store).items()}
    kinds["database"] = database_usage(db)
    kinds["step_states"] = step_state_usage(db)  # inside the database's bytes, not besides
    on_disk = sum(u.bytes for name, u in kinds.items() if name != "step_states")
    return {
        "kinds": {name: asdict(u) for name, u in kinds.items()},
        "total_bytes": on_disk,
        "database_free_bytes": database_free_bytes(db),
        "computed_at": utcnow().isoformat(timespec="seconds"),
        "seconds": round(time.perf_counter() - started, 3),
    }


class UsageCache:
    def __init__(self, db: Database, store: Store, *, ttl_s: float) -> None:
        self.db, self.store, self.ttl_s = db, store, ttl_s
        self._lock = threading.Lock()  # one walk at a time
        self._value: dict | None = None
        self._at = 0.0
        self._refreshing = False

    def _refresh(self) -> dict:
        with self._lock:
            if self._value is not None and time.monotonic() - self._at < self.ttl_s:
                return self._value  # another caller just did it
            try:
                value = measure(self.db, self.store)
            finally:
                self._refreshing = False
            self._value, self._at = value, time.monotonic()
            return value

    def get(self) -> dict:
        """The figures, at most ttl_s old, or older (``stale``) while a refresh runs."""
        value, age = self._value, time.monotonic() - self._at
        if value is None or self.ttl_s == 0:
            value, age = self._refresh(), 0.0
        elif age >= self.ttl_s:
            if not self._refreshing:
                self._refreshing = True
                threading.Thread(target=self._background, name="usage", daemon=True).start()
            return {**value, "age_s": round(age, 1), "stale": True}
        return {**value, "age_s": round(age, 1), "stale": False}

    def _background(self) -> None:
        try:
            self._refresh()
        except Exception:  # the next request tries again; it still has the old figures
            log.exception("disk usage refresh failed")

