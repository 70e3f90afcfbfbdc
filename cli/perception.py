"""`flatcell perception`: what the real cell's perception is measured against — the empty
table (`background`) and the flat fabric's area (`flat-area`) — each captured with one command
(docs/perception.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from cli.common import fail

perception_app = typer.Typer(no_args_is_help=True, help=__doc__)

Images = Annotated[list[Path] | None, typer.Option(
    "--image", help="a frame from the cell's camera (PNG/JPEG; repeat for several)")]
FromCamera = Annotated[bool, typer.Option(
    "--camera", help="grab the frames from the cell's camera (FLATCELL_REAL_CAMERA)")]


def _frames(images: list[Path] | None, camera: bool, count: int) -> list:
    import cv2

    from flatcell.config import get_settings
    from flatcell.images import normalise

    settings = get_settings()
    if bool(images) == camera:
        fail("give --image FILE (one or more) or --camera, not both")
    if camera:
        from real.cell import cell_camera

        cam = cell_camera(settings)
        try:
            return [cam.grab() for _ in range(count)]
        finally:
            cam.close()
    frames = []
    for path in images or []:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            fail(f"cannot read image {path}")
        frames.append(normalise(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), settings.image_size))
    return frames


@perception_app.command()
def background(
    image: Images = None,
    camera: FromCamera = False,
    frames: Annotated[int, typer.Option(help="--camera: frames to average")] = 8,
    out: Annotated[Path | None, typer.Option(
        help="where the model goes (default: the data directory's, which the cell reads)")]
    = None,
) -> None:
    """Capture the empty table (the arms out of view, no cloth): perception then finds fabric
    of any colour on it. Capture it again when the table, the light or the camera changes."""
    from flatcell.config import get_settings
    from flatcell.storage import Store
    from flatcell.vision.background import BackgroundModel

    shots = _frames(image, camera, frames)
    try:
        model = BackgroundModel.fit(shots)
    except ValueError as exc:
        fail(str(exc))
    path = out or Store(get_settings().data_dir).background_model
    model.save(path)
    typer.echo(f"wrote {path}: the empty table from {len(shots)} frame(s) "
               f"{model.shape[1]}×{model.shape[0]}, noise {float(model.spread.mean()):.1f} ΔE")


@perception_app.command("flat-area")
def flat_area(
    image: Images = None,
    camera: FromCamera = False,
    out: Annotated[Path | None, typer.Option(
        help="where the record goes (default: the data directory's, which the cell reads)")]
    = None,
) -> None:
    """Measure the flat fabric's area (coverage's denominator): lay the fabric flat in view
    and run this once per fabric; it replaces FLATCELL_FULL_AREA_PX on the real cell."""
    from flatcell.config import get_settings
    from flatcell.perception import PerceptionSettings, measure_flat_area, save_flat_area
    from flatcell.storage import Store
    from flatcell.vision.background import BackgroundModel
    from flatcell.vision.segment import NoFabricError

    settings = get_settings()
    store = Store(settings.data_dir)
    shot = _frames(image, camera, 1)[0]
    model = (BackgroundModel.load(store.background_model) if store.background_model.exists()
             else None)
    try:
        area = measure_flat_area(shot, PerceptionSettings.of(settings), background=model)
    except (ValueError, NoFabricError) as exc:
        fail(str(exc))
    path = out or store.flat_area
    method = "white-on-black" if model is None else "background"
    save_flat_area(path, area, source="camera" if camera else str(image[0]),  # type: ignore[index]
                   method=method)
    typer.echo(f"wrote {path}: the flat fabric covers {area} px ({method} segmentation)")
