"""`flatcell import-images`, `synth-images` and `export-dataset`: images into the labelling
queue, labels out as a dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.progress import track

from cli.common import database, err, fail, refusals, session
from flatcell.config import get_settings


def _ingest_many(items: list[tuple[str, bytes]], source: str,
                 fabric: str | None) -> tuple[int, int]:
    from flatcell.errors import FlatcellError
    from flatcell.ingest import ingest, prepare
    from flatcell.storage import Store

    settings = get_settings()
    store = Store(settings.data_dir)
    db = database()
    added = seen = 0
    # A bad file is skipped (FlatcellError, below); the database's errors (no tables yet,
    # locked) end the import as one line (refusals).
    with refusals():
        for name, data in track(items, description="ingesting", console=err):
            try:
                # Decoded and segmented before the write lock is taken: a long import beside
                # a running deployment holds SQLite's lock for one row at a time, never for a
                # decode.
                prepared = prepare(data, settings, name=name)
                with db.session(write=True) as s:
                    _, created = ingest(s, store, prepared, settings, source=source,
                                        name=name, fabric_code=fabric)
            except FlatcellError as exc:
                err.print(f"[yellow]skipped[/yellow] {escape(exc.message)}")
                continue
            added += created
            seen += not created
    db.dispose()
    return added, seen


def import_images(
    directory: Path,
    fabric: Annotated[str | None, typer.Option(help="fabric type I–IV")] = None,
) -> None:
    """Import every PNG/JPEG/BMP under DIRECTORY; bad files are reported and skipped."""
    if not directory.is_dir():
        fail(f"{directory} is not a directory")
    paths = sorted(p for p in directory.rglob("*")
                   if p.suffix.lower() in {".png", ".jpg", ".jpeg", ".bmp"})
    added, seen = _ingest_many([(str(p), p.read_bytes()) for p in paths], "import", fabric)
    err.print(f"{added} added, {seen} already present, {len(paths) - added - seen} rejected")


def synth_images(
    count: Annotated[int, typer.Argument(min=1, max=100_000)],
    seed: int = 0,
) -> None:
    """Add COUNT seeded synthetic fabric images to the labelling queue."""
    from flatcell.images import encode_png
    from flatcell.synth import synth_fabric

    s = get_settings()
    items = [(f"synthetic-{seed + i}", encode_png(
        synth_fabric(seed + i, size=s.image_size, full_area_px=s.full_area_px).image))
        for i in range(count)]
    added, seen = _ingest_many(items, "synthetic", None)
    err.print(f"{added} added, {seen} already present")


def export_dataset(
    out: Path,
    fmt: Annotated[str, typer.Option("--format", help="npz, coco or both")] = "both",
    include_oracle: Annotated[bool, typer.Option(help="add simulation-oracle labels")] = False,
) -> None:
    """Write live, not rejected labels: one NPZ per label and/or coco_keypoints.json."""
    from flatcell.db.models import AnnotationSource
    from flatcell.export import coco_keypoints, export_npz, exportable
    from flatcell.storage import Store

    if fmt not in {"npz", "coco", "both"}:
        fail(f"unknown format {fmt!r}; use npz, coco or both")
    settings = get_settings()
    sources = (AnnotationSource.human, AnnotationSource.oracle) if include_oracle \
        else (AnnotationSource.human,)
    with session() as s:
        anns = exportable(s, sources=sources)
        n = len(anns)
        if fmt in {"npz", "both"}:
            n = export_npz(anns, Store(settings.data_dir), settings, out)
        if fmt in {"coco", "both"}:
            out.mkdir(parents=True, exist_ok=True)
            (out / "coco_keypoints.json").write_text(json.dumps(coco_keypoints(anns, settings)))
    err.print(f"{n} labels exported to {out}")
