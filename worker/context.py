"""What a running job can reach: the database, the image store, the cell, its 3-D viewer,
its policies, cancellation."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from flatcell.cell import Cell, FrameSource
from flatcell.config import Settings
from flatcell.db.session import Database
from flatcell.policies import Policy
from flatcell.policies.registry import PolicyCache, load_policy
from flatcell.storage import Store

log = logging.getLogger("flatcell.worker")


class Cancelled(Exception):
    """The job was cancelled; stop between (or inside) operations."""


class LeaseLost(Exception):
    """Another worker holds this job now; stop without writing more."""


@dataclass
class JobContext:
    db: Database
    settings: Settings
    store: Store
    worker_id: str
    job_id: int
    get_cell: Callable[[], Cell]
    viewer: Any = None  # flatcell.cell.Viewer of the worker, if it hosts one
    job_kind: str = ""
    # Run the urgent internal jobs waiting (executed labels), restoring the cell after: the
    # worker sets it for ordinary jobs; jobs call `between` where the cell may be borrowed.
    urgent: Callable[[], None] | None = None
    cancelled: threading.Event = field(default_factory=threading.Event)
    lost: threading.Event = field(default_factory=threading.Event)
    _policies: PolicyCache | None = field(default=None, repr=False)

    def check(self) -> None:
        """Raise if the job must stop: called between operations and inside the simulation."""
        if self.lost.is_set():
            raise LeaseLost(f"job {self.job_id} was taken over by another worker")
        if self.cancelled.is_set():
            raise Cancelled(f"job {self.job_id} was cancelled")

    def between(self) -> None:
        """A safe point between operations: the cell holds nothing a snapshot would not keep,
        so a waiting urgent job (an executed label) may borrow it now."""
        self.check()
        if self.urgent is not None:
            self.urgent()

    def policy(self, name: str) -> Policy:
        """The named policy (flatcell.policies.registry.load_policy), loaded once per job and
        reset each time it is asked for again: a trial starts as with a fresh load."""
        if self._policies is None:
            self._policies = PolicyCache(lambda n: load_policy(
                n, db=self.db, store=self.store, settings=self.settings, cell=self.cell))
        return self._policies.get(name)

    def cell(self) -> Cell:
        """The worker's cell (made once per worker, reused across jobs and fabrics)."""
        cell = self.get_cell()
        if isinstance(cell, FrameSource):
            cell.set_frame_hook(self._on_frame)
        return cell

    def _on_frame(self, cell: Any) -> None:
        self.check()  # cancel even in mid-operation
        if self.viewer is not None:
            self.viewer.on_frame(cell)

    def view(self, method: str, *args: Any, **kwargs: Any) -> None:
        """Tell the viewer something; a viewer error is logged, never fails the job."""
        if self.viewer is None:
            return
        try:
            getattr(self.viewer, method)(*args, **kwargs)
        except Exception:
            log.exception("viewer %s failed", method)
