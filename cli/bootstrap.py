"""`flatcell bootstrap`: what `make run` (and compose, at every start) does first."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.markup import escape

from cli.common import database, err, refusals
from flatcell.config import get_settings


def bootstrap(
    generate: Annotated[int,
                        typer.Option(help="simulated fabrics to render on an empty queue")] = 40,
    synthetic: Annotated[int, typer.Option(help="or synthetic images, added at once")] = 0,
) -> None:
    """First-run setup for `make run`: starter keys, the shipped policies, and something to
    label on an empty database."""
    from sqlalchemy import func, select

    from cli.images import synth_images
    from flatcell.db.models import Image, Job
    from flatcell.jobs.service import create_job
    from flatcell.policies.shipped import register_shipped
    from flatcell.starter_keys import ensure_starter_keys

    settings = get_settings()
    keyfile = settings.data_dir / "starter-keys.txt"
    db = database()
    with refusals(), db.session(write=True) as s:  # no tables yet: says to run db upgrade
        created = ensure_starter_keys(s, keyfile)  # printed once, below, never again
        empty = (s.scalar(select(func.count(Image.id))) == 0
                 and s.scalar(select(func.count(Job.id))) == 0)
        if empty and generate and not synthetic:
            job, _ = create_job(s, "generate", {"count": generate}, created_by=None,
                                idempotency_key="bootstrap-generate")
            err.print(f"queued job {job.id}: render {generate} simulated fabrics to label")
        for name in register_shipped(s, settings.data_dir,
                                     say=lambda note: err.print(escape(note))):
            err.print(f"registered the shipped policy {name}")
    db.dispose()
    if empty and synthetic:
        synth_images(synthetic, seed=0)
    if created:
        err.print(f"new starter keys (log in with one; also in {keyfile}, mode 600):\n"
                  + "\n".join(created))
    elif keyfile.exists():
        err.print(f"starter keys: in {keyfile} (printed only when they are created)")
