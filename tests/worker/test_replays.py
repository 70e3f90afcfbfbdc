"""The replay watcher and the worker's row: the row names a replay only while one plays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import update

import worker.replays
from flatcell.config import Settings
from flatcell.db.models import WorkerRow
from flatcell.db.session import Database
from sim.replay import load_frames
from tests.helpers import PATIENCE_S
from tests.worker.helpers import wait_for
from worker.replays import ReplayWatcher

pytestmark = pytest.mark.timeout(2 * PATIENCE_S + 60)


class FakeViewer:
    """Loads the records as CellViewer.play_files does (a missing one raises), then plays
    until the test ends it."""

    port = 0

    def __init__(self) -> None:
        self.asked: list[list[tuple]] = []
        self.replaying = False
        self.load = True  # False: play without reading the records

    def play_files(self, clips: list[tuple[Path, str, np.ndarray | None]]) -> None:
        self.asked.append(clips)
        for path, _, _ in clips:
            if self.load:
                load_frames(path)
        self.replaying = True


def test_a_replay_that_fails_to_start_leaves_the_row_saying_none(
        settings: Settings, db: Database, monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 22: play_files raised, the row kept replay_trial_id, and the dashboard said
    "Replaying trial N" over a viewer that played nothing until the next request."""
    with db.session(write=True) as s:
        s.add(WorkerRow(id="w-replays", host="test", pid=1))
    monkeypatch.setattr(worker.replays, "replay_clips", lambda db, st, trial, step: [
        (settings.data_dir / "replays" / f"missing-{trial}.npz", f"trial {trial} step 0", None)])
    viewer = FakeViewer()
    watcher = ReplayWatcher(db, settings, "w-replays", viewer, poll_s=0.02)  # type: ignore[arg-type]

    def ask(seq: int, trial: int) -> None:  # what POST /api/workers/{id}/replay writes
        with db.session(write=True) as s:
            s.execute(update(WorkerRow).where(WorkerRow.id == "w-replays").values(
                replay_trial_id=trial, replay_step_index=None, replay_seq=seq))

    def row_trial() -> int | None:
        with db.session() as s:
            row = s.get(WorkerRow, "w-replays")
            assert row is not None
            return row.replay_trial_id

    watcher.start()
    try:
        ask(1, 12)
        wait_for(lambda: len(viewer.asked) == 1, PATIENCE_S, "the viewer to be asked")
        wait_for(lambda: row_trial() is None, PATIENCE_S, "the row to drop the failed replay")
        assert not viewer.replaying
        # A later request that plays is named by the row while it plays, and not after.
        viewer.load = False
        ask(2, 13)
        wait_for(lambda: len(viewer.asked) == 2 and viewer.replaying, PATIENCE_S,
                 "the second replay to start")
        assert row_trial() == 13
        viewer.replaying = False  # it ended (or Back to live)
        wait_for(lambda: row_trial() is None, PATIENCE_S, "the row to drop the ended replay")
    finally:
        watcher.stop()
