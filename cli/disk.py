"""`flatcell gc` (retention of replay records and step snapshots) and `flatcell db backup`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from cli.common import err, fail, refusals
from flatcell.config import get_settings


def _existing_database(url: str) -> None:
    """Refuse a SQLite file that is not there (opening it would create an empty one)."""
    from flatcell.backup import NotSqlite, sqlite_path

    try:
        path = sqlite_path(url)
    except NotSqlite:
        return
    if not path.is_file():
        fail(f"there is no database at {path} (run `flatcell db upgrade`)")


def _size(n: int) -> str:
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024:
            return f"{n} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} TiB"


def gc(
    older_than: Annotated[str | None, typer.Option(
        help="retention: finished trials older than this (7d, 12h, 90m, 2w); "
             "default FLATCELL_RETENTION_DAYS")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="report, remove nothing")] = False,
    vacuum: Annotated[bool, typer.Option(
        "--vacuum", help="then give the freed database pages back to the disk (SQLite: not "
                         "while a job runs)")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """Free the replay records and step snapshots of finished trials past the retention.

    Trials still running, and every trial of a queued or running job, are never touched.
    Step rows, their figures and the step PNGs (the dashboard's images) stay."""
    import datetime as dt

    from flatcell import gc as retention
    from flatcell.db.session import Database
    from flatcell.storage import Store

    settings = get_settings()
    if vacuum and dry_run:
        fail("--vacuum with --dry-run: a dry run changes nothing; drop one of them")
    sizes: tuple[int, int] | None = None
    with refusals():
        age = (dt.timedelta(days=settings.retention_days) if older_than is None
               else retention.parse_age(older_than))
        _existing_database(settings.database_url)
        db = Database(settings)
        try:
            report = retention.collect(db, Store(settings.data_dir), age, dry_run=dry_run)
            if vacuum:
                sizes = retention.vacuum(db)
        finally:
            db.dispose()
    if as_json:
        extra = {} if sizes is None else {"database_bytes_before": sizes[0],
                                          "database_bytes_after": sizes[1]}
        typer.echo(json.dumps(report.as_dict() | extra))
    else:
        verb = "would free" if dry_run else "freed"
        typer.echo(
            f"{verb} {_size(report.bytes_freed)}: {report.step_states} step states "
            f"({_size(report.step_state_bytes)}) and {report.replay_files} replay files "
            f"({_size(report.replay_bytes)}) of {report.trials} finished trials older than "
            f"{older_than or f'{settings.retention_days:g}d'} (before {report.cutoff} UTC)"
            + (f", {report.orphan_replay_dirs} replay folders of deleted trials"
               if report.orphan_replay_dirs else ""))
        if sizes is not None:
            typer.echo(f"vacuum: the database {_size(sizes[0])} → {_size(sizes[1])}")
    for e in report.errors:
        err.print(f"[yellow]not removed[/yellow] {escape(e)}")
    if report.errors:
        raise typer.Exit(1)


def db_backup(
    file: Annotated[Path, typer.Argument(help="where to write the copy (a new file)")],
    force: Annotated[bool, typer.Option("--force", help="replace FILE if it exists")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
) -> None:
    """A consistent copy of the live SQLite database, safe while workers write (SQLite's
    online backup API). PostgreSQL: use pg_dump (the message gives the command)."""
    from flatcell.backup import backup_sqlite

    with refusals():
        report = backup_sqlite(get_settings().database_url, file, overwrite=force)
    if as_json:
        typer.echo(json.dumps(report.as_dict()))
    else:
        err.print(f"{report.source} → {report.target}: {_size(report.bytes)}, {report.pages} "
                  f"pages, integrity {report.integrity}, {report.seconds} s")
