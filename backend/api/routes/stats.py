"""Disk usage per kind of artefact (supervisors and admins): sizes are not public, so they live
here rather than on the open /api/health. The walk is cached (FLATCELL_STATS_CACHE_S)."""

from __future__ import annotations

import threading

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from backend.api.deps import SettingsDep, Supervisor
from flatcell.usage import UsageCache

router = APIRouter(tags=["system"])
_lock = threading.Lock()


class KindUsage(BaseModel):
    files: int = Field(description="files (step_states: stored snapshots; database: 0 on "
                                   "PostgreSQL)")
    bytes: int


class LastGc(BaseModel):
    cutoff: str
    trials: int
    bytes_freed: int
    step_states: int
    replay_files: int
    seconds: float


class DiskStats(BaseModel):
    kinds: dict[str, KindUsage] = Field(description=(
        "images, originals, step_images, replays, checkpoints, sim_library (folders of the data "
        "dir), database (the SQLite file with -wal and -shm, or pg_database_size), "
        "step_states (Step.state inside the database: counted in database too)"))
    total_bytes: int = Field(description="the folders and the database; step_states not again")
    database_free_bytes: int | None = Field(description=(
        "SQLite: free pages inside the database file (reused by new rows; `flatcell gc "
        "--vacuum` returns them to the disk); null on PostgreSQL"))
    computed_at: str = Field(description="when the figures were measured, UTC")
    seconds: float = Field(description="how long the measurement took")
    age_s: float
    stale: bool = Field(description="older than the cache's time; a refresh is under way")
    retention_days: float
    gc_interval_s: float = Field(description="0: the API runs no collector of its own")
    last_gc: LastGc | None = Field(None, description="this API process's last collection")


def _cache(request: Request) -> UsageCache:
    state = request.app.state
    with _lock:
        if getattr(state, "usage_cache", None) is None:
            state.usage_cache = UsageCache(state.db, state.store,
                                           ttl_s=state.settings.stats_cache_s)
        return state.usage_cache


@router.get("/stats", response_model=DiskStats)
def stats(request: Request, settings: SettingsDep, _: Supervisor) -> DiskStats:
    value = _cache(request).get()
    collector = getattr(request.app.state, "gc", None)
    last = collector.last if collector is not None else None
    return DiskStats(
        **value, retention_days=settings.retention_days, gc_interval_s=settings.gc_interval_s,
        last_gc=None if last is None else LastGc(
            cutoff=last.cutoff, trials=last.trials, bytes_freed=last.bytes_freed,
            step_states=last.step_states, replay_files=last.replay_files, seconds=last.seconds))
