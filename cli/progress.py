"""Following jobs from the terminal: a progress bar until they end, then what they came to."""

from __future__ import annotations

import json
import time
from typing import TYPE_CHECKING

import typer
from rich.markup import escape

from cli.common import database, err

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from flatcell.db.models import Job


def fine_progress(s: Session, job: Job) -> float:
    """Progress in the job's own units, with the operations of its running trials as fractions
    of a trial (a flatten job's bar moves every operation, not once per trial)."""
    from sqlalchemy import func, select

    from flatcell.db.models import Step, Trial

    done = float(job.progress_done)
    max_ops = int(job.params.get("max_ops") or 0)
    if job.kind in ("flatten", "collect", "evaluate") and max_ops and not job.status.finished:
        steps = s.scalar(select(func.count(Step.id)).join(Trial).where(
            Trial.job_id == job.id, Trial.status == "running")) or 0
        done += min(steps / max_ops, 0.99)
    return done


def latest(job: Job) -> str:
    """A train or rl job's last epoch as a few words (its network or phase, its losses), else
    ''."""
    last = (job.result or {}).get("latest") if not job.status.finished else None
    if not last:
        return ""
    what = last.get("network") or last.get("phase") or "training"  # train: network; rl: phase
    losses = " ".join(f"{k} {v:.4g}" for k, v in last.items()
                      if k not in ("network", "phase", "epoch", "epochs")
                      and isinstance(v, float))
    return f" · {what} epoch {last.get('epoch', '?')}/{last.get('epochs', '?')} {losses}"


def summary(job: Job) -> str:
    """The result of a finished job in one line (the JSON stays on stdout)."""
    r = job.result or {}
    if "trials" in r:
        return (f"{r['trials']} trials, {r.get('successes', 0)} succeeded, "
                f"{r.get('mean_operations', 0)} operations each on average")
    if "rows" in r:
        return "; ".join(f"{x['policy']} on {x['fabric']}: final {x['final_success_rate']:.0%}, "
                         f"one-op {x['one_op_success_rate']:.0%}, "
                         f"{x['mean_operations']} ops" for x in r["rows"])
    if "policy" in r:
        return f"registered {r['policy']} from {r.get('samples')} samples in {r.get('seconds')} s"
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in r.items()
                     if isinstance(v, int | float | str))


def follow(job_id: int, *, echo_result: bool = True) -> None:
    """A progress bar (with operations inside trials, a train job's losses, an ETA) until the
    job ends; then its status and result summary on stderr and its result JSON on stdout
    (``echo_result``). A job that did not succeed exits 1."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from flatcell.jobs.service import get_job

    db = database()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn())
    try:
        with Progress(*columns, console=err, transient=False) as bar:
            task = bar.add_task(f"job {job_id}", total=None)
            while True:
                with db.session() as s:
                    job = get_job(s, job_id)
                    status, total, error = job.status, job.progress_total, job.error
                    done = fine_progress(s, job)
                    desc = f"job {job_id} {job.kind} {status.value}{latest(job)}"
                    result = job.result
                    said = summary(job) if status.finished else ""
                bar.update(task, completed=done, total=total or None, description=desc)
                if status.finished:
                    break
                time.sleep(0.5)
    finally:
        db.dispose()
    err.print(f"job {job_id} {status.value}" + (f": {escape(error)}" if error else "")
              + (f": {escape(said)}" if said and not error else ""))
    if result is not None and echo_result:
        typer.echo(json.dumps(result))
    if status.value != "succeeded":
        raise typer.Exit(1)


def follow_all(job_ids: list[int], label: str) -> dict[int, dict]:
    """A progress bar over these jobs until all have ended; their status, result and error."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from flatcell.jobs.service import get_job

    db = database()
    columns = (TextColumn("{task.description}"), BarColumn(),
               TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
               TimeRemainingColumn())
    try:
        with Progress(*columns, console=err) as bar:
            task = bar.add_task(label, total=None)
            while True:
                with db.session() as s:
                    jobs = [get_job(s, j) for j in job_ids]
                    done = sum(j.progress_done for j in jobs)
                    total = sum(j.progress_total for j in jobs)
                    out = {j.id: {"status": j.status.value, "result": j.result,
                                  "error": j.error} for j in jobs}
                bar.update(task, completed=done, total=total or None)
                if all(j.status.finished for j in jobs):
                    break
                time.sleep(0.5)
    finally:
        db.dispose()
    return out
