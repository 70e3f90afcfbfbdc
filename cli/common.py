"""What every command group shares: the stderr console, a refusal as one line and exit code 2,
a database session whose refusals become exactly that, stdout kept for results, and job
params' defaults for the options that set them."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from flatcell.config import get_settings

if TYPE_CHECKING:
    from pydantic import BaseModel
    from sqlalchemy.orm import Session

    from flatcell.db.session import Database

err = Console(stderr=True, soft_wrap=True)


def fail(message: str) -> NoReturn:
    """Say why on stderr and exit 2: the command refused, nothing was done."""
    err.print(f"[red]error:[/red] {escape(message)}")
    raise typer.Exit(2)


def database() -> Database:
    from flatcell.db.session import Database

    return Database(get_settings())


@contextmanager
def refusals() -> Iterator[None]:
    """Our refusals and the database's errors (no tables yet, locked, unreachable) as one line
    and exit code 2, not a traceback; a database without its tables says what to run."""
    from sqlalchemy.exc import OperationalError, ProgrammingError

    from flatcell.errors import FlatcellError

    try:
        yield
    except FlatcellError as exc:
        fail(exc.message)
    except (OperationalError, ProgrammingError) as exc:
        reason = str(exc.orig).strip() or type(exc.orig).__name__
        hint = " (run `flatcell db upgrade`)" if "no such table" in reason or \
            "does not exist" in reason else ""
        fail(f"database error: {reason}{hint}")


@contextmanager
def session(*, write: bool = False) -> Iterator[Session]:
    """A database session for one command; a refusal becomes a clear error and exit code 2
    (`refusals`)."""
    db = database()
    try:
        with refusals(), db.session(write=write) as s:
            yield s
    finally:
        db.dispose()


@contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send everything written to stdout meanwhile, by Python or by native code (fd 1), to
    stderr: stdout is kept for the command's result."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def split(text: str) -> list[str]:
    """A comma-separated option as its non-empty parts."""
    return [part.strip() for part in text.split(",") if part.strip()]


def default(model: type[BaseModel], name: str) -> Any:
    """A job params field's default (flatcell.jobs.params owns it) for the option that sets it;
    a list's as the comma-separated text the option takes."""
    value = model.model_fields[name].get_default(call_default_factory=True)
    return ",".join(value) if isinstance(value, list) else value
