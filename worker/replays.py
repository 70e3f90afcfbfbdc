"""Replays on request: the dashboard asks (a row on this worker), the viewer plays.

The API validates a request and bumps `workers.replay_seq`; this thread polls the worker's row
and hands the stored steps' records to the viewer, which plays them in place of the live view.
When the replay ends (or Back to live, or it fails to start), it clears the row's
replay_trial_id/_step_index, so the dashboard, which reads them from GET /api/workers, says so;
a newer request is left alone.
"""

from __future__ import annotations

import logging
import threading

import numpy as np
from sqlalchemy import select, update

from flatcell.cell import Viewer
from flatcell.config import Settings
from flatcell.db.models import Step, WorkerRow
from flatcell.db.session import Database

log = logging.getLogger("flatcell.worker")


def replay_clips(db: Database, settings: Settings, trial_id: int,
                 step_index: int | None) -> list[tuple]:
    """(record file, label, chosen table points) for one step of a trial, or all of them."""
    with db.session() as s:
        q = select(Step).where(Step.trial_id == trial_id, Step.replay_file.is_not(None))
        if step_index is not None:
            q = q.where(Step.index == step_index)
        steps = list(s.scalars(q.order_by(Step.index)))
        return [(settings.data_dir / st.replay_file, f"trial {trial_id} step {st.index}",
                 None if st.action_table_m is None else np.array(st.action_table_m))
                for st in steps if st.replay_file is not None]


class ReplayWatcher:
    def __init__(self, db: Database, settings: Settings, worker_id: str, viewer: Viewer,
                 *, poll_s: float = 0.3) -> None:
        self.db, self.settings, self.worker_id, self.viewer = db, settings, worker_id, viewer
        self.poll_s = poll_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replays", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def _finished(self, seq: int) -> None:
        """The replay of request `seq` is over: the row says no replay, unless asked again."""
        with self.db.session(write=True) as s:
            s.execute(update(WorkerRow).where(WorkerRow.id == self.worker_id,
                                              WorkerRow.replay_seq == seq)
                      .values(replay_trial_id=None, replay_step_index=None))

    def _run(self) -> None:
        seen = 0  # a worker's row starts at 0: anything higher was asked of this process
        playing: int | None = None  # the request whose replay plays
        while not self._stop.wait(self.poll_s):
            try:
                if playing is not None and not self.viewer.replaying:
                    self._finished(playing)
                    playing = None
                with self.db.session() as s:
                    row = s.get(WorkerRow, self.worker_id)
                    if row is None or row.replay_seq == seen:
                        continue
                    seen, trial_id, step_index = (row.replay_seq, row.replay_trial_id,
                                                  row.replay_step_index)
                if trial_id is None:
                    continue
                clips = replay_clips(self.db, self.settings, trial_id, step_index)
                if clips:
                    try:
                        self.viewer.play_files(clips)
                    except Exception:  # nothing plays for it: the row must not say it does
                        self._finished(seen)
                        raise
                    playing = seen
                    log.info("replaying trial %s (%d steps)", trial_id, len(clips))
                else:
                    self._finished(seen)
            except Exception:  # a missing file or a busy database: the next request may work
                log.exception("replay request failed")
