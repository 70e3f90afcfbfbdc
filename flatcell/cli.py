"""The `flatcell` command line. Heavy modules (API, benchmarks) load only when called."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import track

from flatcell.config import get_settings

app = typer.Typer(help="flatcell: dual-arm fabric flattening.", no_args_is_help=True)
db_app = typer.Typer(help="Database migrations.", no_args_is_help=True)
keys_app = typer.Typer(help="API keys and annotators.", no_args_is_help=True)
app.add_typer(db_app, name="db")
app.add_typer(keys_app, name="keys")
sim_app = typer.Typer(help="The simulated cell.", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
err = Console(stderr=True, soft_wrap=True)


def _fail(message: str) -> None:
    err.print(f"[red]error:[/red] {escape(message)}")
    raise typer.Exit(2)


def _database():  # type: ignore[no-untyped-def]
    from flatcell.db.session import Database

    return Database(get_settings())


@app.command()
def serve(
    host: Annotated[str | None, typer.Option(help="bind address (default from settings)")] = None,
    port: Annotated[int | None, typer.Option(help="port (default from settings)")] = None,
) -> None:
    """Run the API and the frontend (uvicorn)."""
    import uvicorn

    s = get_settings()
    uvicorn.run("backend.main:create_app", factory=True, host=host or s.api_host,
                port=port or s.api_port, log_level="info")


@db_app.command("upgrade")
def db_upgrade(revision: str = "head") -> None:
    """Migrate the database up (creates it if missing)."""
    from flatcell.db.migrate import upgrade

    upgrade(get_settings().database_url, revision)
    err.print(f"database at {revision}: {get_settings().database_url}")


@db_app.command("downgrade")
def db_downgrade(revision: str = "base") -> None:
    """Migrate the database down."""
    from flatcell.db.migrate import downgrade

    downgrade(get_settings().database_url, revision)


def _ingest_many(items: list[tuple[str, bytes]], source: str, fabric: str | None) -> tuple[int, int]:
    from flatcell.errors import FlatcellError
    from flatcell.images import ImageStore
    from flatcell.ingest import ingest

    settings = get_settings()
    store = ImageStore(settings.data_dir)
    db = _database()
    added = seen = 0
    for name, data in track(items, description="ingesting", console=err):
        try:
            with db.session(write=True) as session:
                _, created = ingest(session, store, data, settings, source=source, name=name,
                                    fabric_code=fabric)
        except FlatcellError as exc:
            err.print(f"[yellow]skipped[/yellow] {escape(exc.message)}")
            continue
        added += created
        seen += not created
    db.dispose()
    return added, seen


@app.command("import-images")
def import_images(
    directory: Path,
    fabric: Annotated[str | None, typer.Option(help="fabric type I–IV")] = None,
) -> None:
    """Import every PNG/JPEG/BMP under DIRECTORY; bad files are reported and skipped."""
    if not directory.is_dir():
        _fail(f"{directory} is not a directory")
    paths = sorted(p for p in directory.rglob("*")
                   if p.suffix.lower() in {".png", ".jpg", ".jpeg", ".bmp"})
    added, seen = _ingest_many([(str(p), p.read_bytes()) for p in paths], "import", fabric)
    err.print(f"{added} added, {seen} already present, {len(paths) - added - seen} rejected")


@app.command("synth-images")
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


@app.command("export-dataset")
def export_dataset(
    out: Path,
    fmt: Annotated[str, typer.Option("--format", help="npz, coco or both")] = "both",
    include_oracle: Annotated[bool, typer.Option(help="add simulation-oracle labels")] = False,
) -> None:
    """Write live, not rejected labels: one NPZ per label and/or coco_keypoints.json."""
    from flatcell.db.models import AnnotationSource
    from flatcell.export import coco_keypoints, export_npz, exportable
    from flatcell.images import ImageStore

    if fmt not in {"npz", "coco", "both"}:
        _fail(f"unknown format {fmt!r}; use npz, coco or both")
    settings = get_settings()
    sources = (AnnotationSource.human, AnnotationSource.oracle) if include_oracle \
        else (AnnotationSource.human,)
    db = _database()
    with db.session() as session:
        anns = exportable(session, sources=sources)
        n = len(anns)
        if fmt in {"npz", "both"}:
            n = export_npz(anns, ImageStore(settings.data_dir), settings, out)
        if fmt in {"coco", "both"}:
            out.mkdir(parents=True, exist_ok=True)
            (out / "coco_keypoints.json").write_text(json.dumps(coco_keypoints(anns, settings)))
    db.dispose()
    err.print(f"{n} labels exported to {out}")


@keys_app.command("create")
def keys_create(name: str, role: str) -> None:
    """Create a key for NAME with ROLE (demonstrator, supervisor, client, admin); prints it once."""
    from flatcell.auth import create_key
    from flatcell.errors import FlatcellError

    db = _database()
    try:
        with db.session(write=True) as session:
            _, key = create_key(session, name, role)
    except FlatcellError as exc:
        _fail(exc.message)
    finally:
        db.dispose()
    typer.echo(key)


@keys_app.command("list")
def keys_list() -> None:
    """Annotators, their roles and key prefixes."""
    from sqlalchemy import select

    from flatcell.db.models import ApiKey

    db = _database()
    with db.session() as session:
        for k in session.scalars(select(ApiKey).order_by(ApiKey.id)):
            state = "revoked" if k.revoked_at else "live"
            typer.echo(f"{k.prefix}  {k.annotator.name:<24} {k.annotator.role.value:<13} {state}")
    db.dispose()


@keys_app.command("revoke")
def keys_revoke(prefix: str) -> None:
    from flatcell.auth import revoke_key
    from flatcell.errors import FlatcellError

    db = _database()
    try:
        with db.session(write=True) as session:
            revoke_key(session, prefix)
    except FlatcellError as exc:
        _fail(exc.message)
    finally:
        db.dispose()


@app.command()
def bootstrap(
    synthetic: Annotated[int, typer.Option(help="synthetic images to add to an empty queue")] = 40,
) -> None:
    """First-run setup for `make run`: starter keys and something to label on an empty database."""
    from sqlalchemy import func, select

    from flatcell.auth import create_key
    from flatcell.db.models import Annotator, Image

    settings = get_settings()
    keyfile = settings.data_dir / "starter-keys.txt"
    db = _database()
    with db.session(write=True) as session:
        if session.scalar(select(func.count(Annotator.id))) == 0:
            lines = [f"{role:<13} {create_key(session, name, role)[1]}"
                     for name, role in (("admin", "admin"), ("supervisor", "supervisor"),
                                        ("demonstrator", "demonstrator"))]
            keyfile.parent.mkdir(parents=True, exist_ok=True)
            keyfile.write_text("\n".join(lines) + "\n")
            os.chmod(keyfile, 0o600)
        empty = session.scalar(select(func.count(Image.id))) == 0
    db.dispose()
    if empty and synthetic:
        synth_images(synthetic, seed=0)
    if keyfile.exists():
        err.print(f"starter keys (log in with one) in {keyfile}:\n{keyfile.read_text()}")


@sim_app.command("demo")
def sim_demo(
    seed: int = 0,
    fabric: Annotated[str, typer.Option(help="fabric type I–IV")] = "I",
    tier: Annotated[str, typer.Option(help="buckles or corner")] = "buckles",
    policy: Annotated[str, typer.Option(help="oracle or random")] = "oracle",
    out: Annotated[Path, typer.Option(help="where the PNGs go")] = Path("data/demo"),
    overview: Annotated[bool, typer.Option(help="also render the whole cell in 3D")] = False,
) -> None:
    """One seeded operation: before/after PNGs with the points drawn, coverage and reward."""
    import cv2
    import numpy as np

    from flatcell.cell import Action, reward
    from flatcell.perception import perceive
    from sim.cell import SimCell
    from sim.oracle import Oracle

    if policy not in {"oracle", "random"}:
        _fail(f"unknown policy {policy!r}; use oracle or random")
    try:
        cell = SimCell(fabric)
        obs = cell.reset(seed, fabric, tier)
    except ValueError as exc:
        _fail(str(exc))
    seen = perceive(obs.image, full_area_px=cell.full_area_px)
    if policy == "oracle":
        action = Oracle(cell).choose(obs).action
    else:
        rng = np.random.default_rng(seed)
        c = seen.candidates
        action = Action(left=tuple(map(float, c.left[rng.integers(len(c.left))])),
                        right=tuple(map(float, c.right[rng.integers(len(c.right))])))
    out.mkdir(parents=True, exist_ok=True)
    stem = f"seed{seed}-{fabric}-{tier}-{policy}"
    if overview:  # the whole cell, both pads over their points, before the press
        state = cell.save_state()
        cell.hover(action)
        cv2.imwrite(str(out / f"{stem}-cell.png"),
                    cv2.cvtColor(cell.render("overview", (480, 640)), cv2.COLOR_RGB2BGR))
        cell.restore_state(state)
    outcome = cell.execute(action)
    after = cell.observe()
    cov_after = perceive(after.image, full_area_px=cell.full_area_px).coverage
    from flatcell.vision.maps import draw_points

    for name, img in (("before", obs.image), ("after", after.image)):
        drawn = draw_points(img, [action.left], [action.right], radius_px=4)
        cv2.imwrite(str(out / f"{stem}-{name}.png"), cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR))
    cell.close()
    typer.echo(json.dumps({
        "seed": seed, "fabric": fabric, "tier": tier, "policy": policy,
        "left_px": action.left, "right_px": action.right, "stop": outcome.stop_reason,
        "travel_m": round(outcome.travel_m, 4), "peak_force_n": round(outcome.peak_force_n, 3),
        "coverage_before": round(seen.coverage, 4), "coverage_after": round(cov_after, 4),
        "reward": round(reward(seen.coverage, cov_after), 4),
        "images": [str(out / f"{stem}-before.png"), str(out / f"{stem}-after.png")],
    }))


@app.command()
def bench(
    name: str,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    quick: Annotated[bool, typer.Option(help="a small run, for smoke tests")] = False,
) -> None:
    """Run benchmark NAME and print its figures."""
    from bench import registry

    if name not in registry.BENCHES:
        _fail(f"unknown benchmark {name!r}; choose from {sorted(registry.BENCHES)}")
    figures = registry.BENCHES[name](quick)
    if as_json:
        sys.stdout.write(json.dumps(figures) + "\n")
    else:
        for k, v in figures.items():
            typer.echo(f"{k}: {v}")


if __name__ == "__main__":
    app()
