"""`flatcell worker`: claim one job at a time, run it, renew its lease by heartbeat.

A heartbeat thread renews the job's lease every third of its length and polls for
cancellation every 0.25 s; the running job checks those flags between operations and inside
the simulation, so a cancel lands within a second. A worker killed outright stops renewing,
its lease expires, and another worker takes the job over where the steps end.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
import uuid

from sqlalchemy import delete
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from flatcell.cell import Cell, Snapshots, Viewer
from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus, WorkerRow, utcnow
from flatcell.db.session import Database, backoff_s, is_transient
from flatcell.errors import Conflict, FlatcellError, unexpected_error
from flatcell.jobs import queue, service
from flatcell.jobs.access import get_job
from flatcell.jobs.params import INTERNAL_KINDS, parse_stored
from flatcell.stops import WATCH_S, acknowledge, describe, latest_stop_id, stops_after
from flatcell.storage import Store
from worker.cells import make_cell, make_viewer
from worker.context import Cancelled, JobContext, LeaseLost
from worker.kinds import RUNNERS, finalize_sharded
from worker.replays import ReplayWatcher

VIEWER_NAMES = {"execute-label": "executing a demonstrator's label"}
log = logging.getLogger("flatcell.worker")
POLL_S = 0.25


class Worker:
    def __init__(self, settings: Settings, *, worker_id: str | None = None,
                 lease_s: float = 10.0, idle_sleep_s: float = 0.2,
                 kinds: tuple[str, ...] | None = None) -> None:
        self.settings = settings
        self.db = Database(settings)
        self.store = Store(settings.data_dir)
        self.id = worker_id or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.lease_s = lease_s
        unknown = sorted(set(kinds or ()) - set(RUNNERS))
        if unknown:
            raise ValueError(f"unknown job kinds {unknown}; choose from {sorted(RUNNERS)}")
        self.kinds = kinds  # None: every kind (a GPU machine might take only train)
        if kinds is None and settings.cell != "sim":  # executed labels need the simulated cell
            self.kinds = tuple(k for k in RUNNERS if k not in INTERNAL_KINDS)
        self.idle_sleep_s = idle_sleep_s
        self._cell: Cell | None = None
        self.current_job_id: int | None = None  # the job run_job runs now (not inline ones)
        self.viewer: Viewer | None = None
        self.viewer_url: str | None = None

    def cell(self) -> Cell:
        if self._cell is None:
            self._cell = make_cell(self.settings)
        return self._cell

    def _start_viewer(self) -> None:
        """The 3-D viewer of this worker's cell, on loopback unless configured otherwise. A
        worker without one still works (the dashboard says it has none)."""
        s = self.settings
        if not s.viewer_enabled:
            return
        try:
            self.viewer = make_viewer(s.cell, host=s.viser_host, port=s.viser_port,
                                      fps=s.viewer_fps)
        except Exception:
            log.exception("no 3-D viewer: it failed to start")
            return
        if self.viewer is None:
            return
        host = s.viewer_advertise_host or (
            socket.gethostname() if s.viser_host in ("0.0.0.0", "::") else s.viser_host)
        self.viewer_url = f"http://{host}:{self.viewer.port}"
        log.info("3-D viewer at %s", self.viewer_url)

    def _register(self, job_id: int | None) -> None:
        def write(s: Session) -> None:
            row = s.get(WorkerRow, self.id)
            if row is None:
                row = WorkerRow(id=self.id, host=socket.gethostname(), pid=os.getpid())
                s.add(row)
            row.heartbeat_at = utcnow()
            row.job_id = job_id
            row.viewer_url = self.viewer_url

        self.db.run(write, what="worker heartbeat")

    def _claim(self, kinds: tuple[str, ...] | None, lease_s: float) -> int | None:
        def claim(s: Session) -> int | None:
            job = queue.claim(s, self.id, lease_s=lease_s, kinds=kinds)
            return job.id if job else None

        return self.db.run(claim, what="claim")

    def run(self, *, stop: threading.Event | None = None, max_jobs: int | None = None,
            exit_when_idle: bool = False) -> int:
        """Work until stopped (or after max_jobs, or when the queue is empty); returns jobs run."""
        stop = stop or threading.Event()
        ran = 0
        last_beat = 0.0
        self._start_viewer()
        watching = threading.Event()
        stops = threading.Thread(target=self._watch_stops, args=(watching,), daemon=True,
                                 name="stop-watcher")
        stops.start()
        replays = None
        if self.viewer is not None:
            replays = ReplayWatcher(self.db, self.settings, self.id, self.viewer)
            replays.start()
        busy = 0  # transient database errors in a row, past the session's own retries
        try:
            while not stop.is_set() and (max_jobs is None or ran < max_jobs):
                try:
                    if time.monotonic() - last_beat > 2.0:
                        self._register(None)
                        last_beat = time.monotonic()
                    job_id = self._claim(self.kinds, self.lease_s)
                    busy = 0
                except DBAPIError as exc:
                    if not is_transient(exc):
                        raise
                    # Still locked after every retry: the worker waits and asks again; a
                    # dead worker would leave the queue to stall.
                    log.warning("the database is busy (%s); asking again", exc.orig)
                    stop.wait(backoff_s(busy, base_s=0.5, cap_s=10.0))
                    busy += 1
                    continue
                if job_id is None:
                    if exit_when_idle:
                        break
                    stop.wait(self.idle_sleep_s)
                    continue
                self.run_job(job_id)
                ran += 1
        finally:
            watching.set()
            stops.join(timeout=5)
            try:
                self.db.run(lambda s: s.execute(delete(WorkerRow).where(WorkerRow.id == self.id)),
                            what="worker sign-off")
            except DBAPIError:  # its row goes stale and the dashboard shows it gone
                log.exception("could not remove this worker's row")
            if replays is not None:
                replays.stop()
            self.close()
        return ran

    def _watch_stops(self, done: threading.Event) -> None:
        """Every WATCH_S: a person's stop for this cell (or every cell) halts its arms at once,
        cancels the job it runs, and is acknowledged. Stops from before this worker began are
        not its own."""
        try:
            last = self.db.run(latest_stop_id, write=False, what="stops")
        except DBAPIError:
            log.exception("the stop watcher could not start; stops will not reach this worker")
            return
        while not done.wait(WATCH_S):
            try:
                with self.db.session() as s:
                    new = [(row.id, describe(row)) for row in stops_after(s, last, self.id)]
            except DBAPIError:  # a busy database: ask again at the next beat
                continue
            for stop_id, text in new:
                last = max(last, stop_id)
                if self._cell is not None:
                    self._cell.stop(text)
                job_id = self.current_job_id

                def ack(s: Session, stop_id: int = stop_id, job_id: int | None = job_id) -> None:
                    acknowledge(s, stop_id, self.id, job_id)
                    job = s.get(Job, job_id) if job_id is not None else None
                    if job is not None and not job.status.finished:
                        target = job.parent_id or job.id
                        with contextlib.suppress(Conflict):  # it ended meanwhile
                            service.cancel_job(s, target)

                try:
                    self.db.run(ack, what=f"acknowledge stop {stop_id}")
                except DBAPIError:
                    log.exception("stop %s: halted, but not acknowledged", stop_id)
                log.warning("%s: the cell is halted%s", text,
                            f" and job {job_id} cancelled" if job_id is not None else "")

    def close(self) -> None:
        """Release the viewer, the cell (its EGL renderer) and the database pool. A renderer
        left to the garbage collector may be freed on another thread, where EGL refuses it."""
        if self.viewer is not None:
            self.viewer.close()
            self.viewer = None
        if self._cell is not None:
            self._cell.close()
            self._cell = None
        self.db.dispose()

    def _heartbeat(self, ctx: JobContext, done: threading.Event) -> None:
        last_renew = time.monotonic()
        while not done.wait(POLL_S):
            try:
                renew = time.monotonic() - last_renew >= self.lease_s / 3
                with self.db.session(write=renew) as s:
                    if renew:
                        ours, cancel = queue.heartbeat(s, ctx.job_id, self.id,
                                                       lease_s=self.lease_s)
                        row = s.get(WorkerRow, self.id)
                        if row is not None:
                            row.heartbeat_at = utcnow()
                        last_renew = time.monotonic()
                    else:
                        job = get_job(s, ctx.job_id)
                        ours = job.worker_id == self.id and job.status == JobStatus.running
                        cancel = job.cancel_requested
                if not ours:
                    ctx.lost.set()
                if cancel:
                    ctx.cancelled.set()
            except Exception:  # a busy database: try again at the next beat
                log.exception("heartbeat failed")

    def _urgent_kinds(self) -> tuple[str, ...]:
        kinds = tuple(k for k in INTERNAL_KINDS if self.kinds is None or k in self.kinds)
        return kinds if self.settings.cell == "sim" else ()

    def run_urgent(self, outer: JobContext) -> None:
        """Between two operations of ``outer``: run the urgent internal jobs waiting (executed
        labels, each one operation), then put the cell back as it was (its snapshot), so a
        label lands within seconds even while this worker runs a long job."""
        kinds = self._urgent_kinds()
        if not kinds:
            return
        with self.db.session() as s:
            if not queue.urgent_waiting(s, kinds):
                return
        cell = self._cell
        snap = cell.snapshot() if isinstance(cell, Snapshots) else None
        try:
            while True:
                job_id = self._claim(kinds, max(self.lease_s, 30.0))
                if job_id is None:
                    break
                self.run_job(job_id, inline=True)
        finally:
            if snap is not None and isinstance(cell, Snapshots):
                cell.restore(snap)
            outer.cell()  # its frame hook (cancel, viewer) again
            self._register(outer.job_id)

    def run_job(self, job_id: int, *, inline: bool = False) -> JobStatus:
        ctx = JobContext(db=self.db, settings=self.settings, store=self.store,
                         worker_id=self.id, job_id=job_id, get_cell=self.cell,
                         viewer=None if inline else self.viewer)
        if not inline:
            ctx.urgent = lambda: self.run_urgent(ctx)
            self.current_job_id = job_id
        self._register(job_id)
        done = threading.Event()
        beat = threading.Thread(target=self._heartbeat, args=(ctx, done), daemon=True)
        beat.start()
        status, error, result = JobStatus.succeeded, None, None
        try:
            with self.db.session() as s:
                job = get_job(s, job_id)
            ctx.job_kind = job.kind
            # A viewer names what supervisors know: an internal kind (a demonstrator's label
            # executed) by what it does, as the dashboard does, not by its queue name.
            ctx.view("show_status", job_id=job_id,
                     kind=VIEWER_NAMES.get(job.kind, job.kind))
            # The params as their kind's model, parsed once here: the runner reads no dict.
            result = RUNNERS[job.kind](ctx, job, parse_stored(job.kind, job.params))
        except Cancelled:
            status = JobStatus.cancelled
        except LeaseLost:
            log.warning("job %s: lease lost, leaving it to its new worker", job_id)
            done.set()
            return JobStatus.running
        except FlatcellError as exc:
            status, error = JobStatus.failed, exc.message
        except Exception as exc:  # recorded on the job (logged), the worker carries on
            # The client reads what failed in words; the traceback, with the server's paths,
            # stays in this worker's log.
            log.exception("job %s failed", job_id)
            status, error = JobStatus.failed, unexpected_error(exc)
        finally:
            done.set()
            beat.join(timeout=5)

        def finish(s: Session) -> None:
            if queue.finish(s, job_id, self.id, status, error=error, result=result):
                queue.finish_parent(s, job_id, finalize_sharded)

        self.db.run(finish, what=f"finish job {job_id}")
        if not inline:
            self.current_job_id = None
            self._register(None)
            ctx.view("show_status", job_id=None)
        log.info("job %s %s", job_id, status.value)
        return status
