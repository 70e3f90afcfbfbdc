"""Retention: free the replay records and step snapshots of finished trials past an age.

What goes: the 3-D replay records (``replays/trialN/stepK.npz``, and ``Step.replay_file``
cleared) and the step snapshots (``Step.state`` set to NULL) of trials that are finished
(``Trial.status != 'running'``), whose job, and the job's parent for a shard, is neither queued
nor running, and that finished before the cutoff (``Trial.finished_at``, else the job's
``finished_at``, else when the trial was created). A snapshot is what a takeover resumes a
*running* trial from, and a replay is what the viewer plays; a finished trial needs neither to
show on the dashboard. What stays: every row (trials, steps, their coverage, rewards and
actions) and the step PNGs (the before/after images the dashboard shows; content-addressed and
shared between steps, so they are not the collector's to delete).

Also swept: ``replays/trialN`` folders of trials that no longer exist, once older than the
cutoff. Work goes in batches of trials, each one short write transaction, so the collector
never holds SQLite's write lock for long while workers write steps.
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import re
import shutil
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from sqlalchemy import ColumnElement, Select, exists, func, not_, or_, select, update
from sqlalchemy.orm import InstrumentedAttribute, Session, aliased

from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus, Step, Trial, utcnow
from flatcell.db.session import Database
from flatcell.errors import Conflict, InvalidInput
from flatcell.storage import Store

log = logging.getLogger("flatcell.gc")

_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400, "w": 7 * 86400}
_AGE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([smhdw])\s*$", re.IGNORECASE)
_TRIAL_DIR = re.compile(r"^trial(\d+)$")
BATCH_TRIALS = 200


def parse_age(text: str) -> dt.timedelta:
    """``7d``, ``12h``, ``30m``, ``90s``, ``2w`` (a number and one unit) as a timedelta."""
    match = _AGE.match(text)
    if match is None:
        raise InvalidInput(
            f"--older-than takes a number and a unit (s, m, h, d or w), as in 7d or 12h; "
            f"got {text!r}")
    seconds = float(match.group(1)) * _UNITS[match.group(2).lower()]
    if seconds > 100 * 365 * 86400:
        raise InvalidInput(f"--older-than {text!r} is more than 100 years")
    return dt.timedelta(seconds=seconds)


@dataclass
class GcReport:
    """What a collection freed (or, with dry_run, would free)."""

    dry_run: bool
    older_than_s: float
    cutoff: str  # naive UTC, ISO 8601
    trials: int = 0  # finished trials that had something to free
    step_states: int = 0
    step_state_bytes: int = 0
    replay_files: int = 0
    replay_bytes: int = 0
    orphan_replay_dirs: int = 0  # replays/trialN of trials no longer in the database
    seconds: float = 0.0
    errors: list[str] = field(default_factory=list)  # files that could not be removed

    @property
    def bytes_freed(self) -> int:
        return self.step_state_bytes + self.replay_bytes

    def as_dict(self) -> dict:
        return {**asdict(self), "bytes_freed": self.bytes_freed}


def _active(status: InstrumentedAttribute[JobStatus]) -> ColumnElement[bool]:
    return status.in_([JobStatus.queued, JobStatus.running])


def _eligible(cutoff: dt.datetime, after_id: int, limit: int) -> Select[int]:
    """Finished trials past the cutoff with a snapshot or a replay left, by id after after_id."""
    parent = aliased(Job)
    ended = func.coalesce(Trial.finished_at, Job.finished_at, Trial.created_at)
    has_data = exists(select(Step.id).where(
        Step.trial_id == Trial.id, or_(Step.state.is_not(None), Step.replay_file.is_not(None))))
    return (
        select(Trial.id)
        .join(Job, Job.id == Trial.job_id)
        .outerjoin(parent, parent.id == Job.parent_id)
        .where(Trial.id > after_id, Trial.status != "running", not_(_active(Job.status)),
               or_(parent.id.is_(None), not_(_active(parent.status))),
               ended < cutoff, has_data)
        .order_by(Trial.id)
        .limit(limit)
    )


def _within(root: Path, path: Path) -> bool:
    try:
        path.resolve().relative_to(root.resolve())
    except ValueError:
        return False
    return True


def _files_of(store: Store, trial_id: int, rels: Iterable[str]) -> dict[Path, int]:
    """The replay files of one trial on disk (its folder, and whatever its rows name), sizes."""
    replays = store.root / "replays"
    found: dict[Path, int] = {}
    folder = replays / f"trial{trial_id}"
    candidates = [store.path(r) for r in rels]
    if folder.is_dir():
        candidates += [p for p in folder.rglob("*") if p.is_file() or p.is_symlink()]
    for path in candidates:
        if path in found or not _within(replays, path):
            continue
        try:
            found[path] = path.lstat().st_size
        except FileNotFoundError:
            continue
    return found


def _remove(paths: Iterable[Path], report: GcReport) -> None:
    for path in paths:
        try:
            path.unlink(missing_ok=True)
        except OSError as exc:
            report.errors.append(f"{path}: {exc.strerror or exc}")


def _prune_dir(folder: Path) -> None:
    """Remove a trial's replay folder if nothing is left in it."""
    try:
        for sub in sorted((p for p in folder.rglob("*") if p.is_dir()), reverse=True):
            sub.rmdir()
        folder.rmdir()
    except OSError:
        pass  # not empty (a file the collector could not remove) or already gone


def _batch(session: Session, store: Store, cutoff: dt.datetime, after_id: int, *,
           dry_run: bool, report: GcReport) -> tuple[list[int], dict[Path, int]]:
    ids = list(session.scalars(_eligible(cutoff, after_id, BATCH_TRIALS)))
    if not ids:
        return [], {}
    n_states, n_bytes = session.execute(
        select(func.count(Step.state), func.coalesce(func.sum(func.length(Step.state)), 0))
        .where(Step.trial_id.in_(ids))).one()
    rels: dict[int, list[str]] = {i: [] for i in ids}
    for step_trial, rel in session.execute(select(Step.trial_id, Step.replay_file).where(
            Step.trial_id.in_(ids), Step.replay_file.is_not(None))):
        if rel is not None:
            rels[step_trial].append(rel)
    files: dict[Path, int] = {}
    for trial_id in ids:
        files.update(_files_of(store, trial_id, rels[trial_id]))
    if not dry_run:
        # The same conditions again in the UPDATE: a trial does not come back to life between
        # the SELECT and here on SQLite (one write transaction), and this keeps it so elsewhere.
        still = select(Trial.id).where(Trial.id.in_(ids), Trial.status != "running")
        session.execute(update(Step).where(
            Step.trial_id.in_(still),
            or_(Step.state.is_not(None), Step.replay_file.is_not(None)))
            .values(state=None, replay_file=None).execution_options(synchronize_session=False))
    report.trials += len(ids)
    report.step_states += int(n_states)
    report.step_state_bytes += int(n_bytes)
    report.replay_files += len(files)
    report.replay_bytes += sum(files.values())
    return ids, files


def _orphans(db: Database, store: Store, cutoff: dt.datetime, *, dry_run: bool,
             report: GcReport) -> None:
    """replays/trialN folders whose trial is gone (a deleted job), older than the cutoff."""
    replays = store.root / "replays"
    if not replays.is_dir():
        return
    by_id: dict[int, Path] = {}
    with os.scandir(replays) as it:
        for entry in it:
            m = _TRIAL_DIR.match(entry.name)
            if m and entry.is_dir(follow_symlinks=False):
                by_id[int(m.group(1))] = Path(entry.path)
    ids = sorted(by_id)
    limit = cutoff.replace(tzinfo=dt.UTC).timestamp()
    for start in range(0, len(ids), 500):
        chunk = ids[start:start + 500]
        with db.session() as s:
            known = set(s.scalars(select(Trial.id).where(Trial.id.in_(chunk))))
        for trial_id in chunk:
            folder = by_id[trial_id]
            if trial_id in known:
                continue
            files = {p: p.lstat().st_size for p in folder.rglob("*")
                     if p.is_file() or p.is_symlink()}
            newest = max([folder.stat().st_mtime,
                          *(p.lstat().st_mtime for p in files)])
            if newest >= limit:
                continue
            report.orphan_replay_dirs += 1
            report.replay_files += len(files)
            report.replay_bytes += sum(files.values())
            if not dry_run:
                shutil.rmtree(folder, onerror=lambda _f, p, e: report.errors.append(
                    f"{p}: {e[1]}"))


def collect(db: Database, store: Store, older_than: dt.timedelta, *, dry_run: bool = False,
            now: dt.datetime | None = None) -> GcReport:
    """Free what finished trials older than ``older_than`` keep; see the module's docstring."""
    if older_than < dt.timedelta(0):
        raise InvalidInput("the retention cannot be negative")
    started = time.perf_counter()
    cutoff = (now or utcnow()) - older_than
    report = GcReport(dry_run=dry_run, older_than_s=older_than.total_seconds(),
                      cutoff=cutoff.isoformat(timespec="seconds"))
    after_id = 0
    while True:
        with db.session(write=not dry_run) as s:
            ids, files = _batch(s, store, cutoff, after_id, dry_run=dry_run, report=report)
        if not ids:
            break
        after_id = ids[-1]
        if not dry_run:  # the rows no longer name them (committed above): now the files
            _remove(files, report)
            for trial_id in ids:
                _prune_dir(store.root / "replays" / f"trial{trial_id}")
    _orphans(db, store, cutoff, dry_run=dry_run, report=report)
    report.seconds = round(time.perf_counter() - started, 3)
    return report


def vacuum(db: Database) -> tuple[int, int]:
    """Give the pages that collections freed inside the database back to the file system;
    returns the database's bytes (with SQLite's -wal) before and after.

    SQLite: VACUUM rewrites the file and holds the write lock while it does (0.14 s for a
    100 MB database here), so it is refused while a job runs: a worker's step write would wait
    on it. PostgreSQL: a plain VACUUM of the steps table, which blocks no writer; it makes the
    space reusable rather than shrinking the files (VACUUM FULL would lock the table)."""
    from flatcell.usage import database_usage

    before = database_usage(db).bytes
    if db.engine.dialect.name == "sqlite":
        with db.session() as s:
            running = s.scalar(select(func.count(Job.id)).where(
                Job.status == JobStatus.running))
        if running:
            raise Conflict(f"{running} job(s) running: VACUUM holds SQLite's write lock while "
                           "it rewrites the file, and their workers would wait on it; "
                           "vacuum when no job runs")
        raw = db.engine.raw_connection()
        try:
            cur = raw.cursor()
            cur.execute("VACUUM")
            cur.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            cur.close()
        finally:
            raw.close()
    elif db.engine.dialect.name == "postgresql":
        with db.engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
            c.exec_driver_sql("VACUUM (ANALYZE) steps")
    return before, database_usage(db).bytes


class PeriodicCollector:
    """Runs :func:`collect` every ``interval_s`` in a daemon thread (the API process's, when
    ``FLATCELL_GC_INTERVAL_S`` > 0); a failed run is logged and the next one tries again."""

    def __init__(self, db: Database, store: Store, *, interval_s: float, retention: dt.timedelta,
                 on_report: Callable[[GcReport], None] | None = None) -> None:
        self.db, self.store, self.interval_s, self.retention = db, store, interval_s, retention
        self.on_report = on_report
        self.last: GcReport | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gc", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.last = collect(self.db, self.store, self.retention)
            except Exception:  # a busy or unreachable database: try again next time
                log.exception("gc failed")
                continue
            r = self.last
            if r.trials or r.orphan_replay_dirs:
                log.info("gc freed %d bytes: %d step states, %d replay files of %d trials",
                         r.bytes_freed, r.step_states, r.replay_files, r.trials)
            if self.on_report is not None:
                self.on_report(r)


def periodic(settings: Settings, db: Database, store: Store) -> PeriodicCollector | None:
    """The collector a process runs on its own, started; None when FLATCELL_GC_INTERVAL_S is 0."""
    if settings.gc_interval_s <= 0:
        return None
    collector = PeriodicCollector(db, store, interval_s=settings.gc_interval_s,
                                  retention=dt.timedelta(days=settings.retention_days))
    collector.start()
    return collector


__all__ = ["GcReport", "PeriodicCollector", "collect", "parse_age", "periodic", "vacuum"]
