"""Dataset export over HTTP: COCO keypoints JSON, or a zip of the training NPZ files."""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import Response

from backend.api.deps import ReadSession, SettingsDep, StoreDep, Supervisor
from flatcell.db.models import AnnotationSource
from flatcell.export import coco_keypoints, export_npz, exportable

router = APIRouter(prefix="/export", tags=["export"])


def _sources(include_oracle: bool) -> tuple[AnnotationSource, ...]:
    return (AnnotationSource.human, AnnotationSource.oracle) if include_oracle \
        else (AnnotationSource.human,)


@router.get("/coco")
def export_coco(session: ReadSession, settings: SettingsDep, _: Supervisor,
                include_oracle: bool = False) -> dict[str, object]:
    """Live, not rejected labels as COCO keypoints (left then right)."""
    return coco_keypoints(exportable(session, sources=_sources(include_oracle)), settings)


@router.get("/npz", response_class=Response,
            responses={200: {"content": {"application/zip": {}}}})
def export_npz_zip(session: ReadSession, settings: SettingsDep, store: StoreDep, _: Supervisor,
                   include_oracle: bool = False) -> Response:
    """A zip of one NPZ per label (seg, mask, candidates, grasp, points) and index.json."""
    annotations = exportable(session, sources=_sources(include_oracle))
    buf = io.BytesIO()
    with tempfile.TemporaryDirectory() as tmp:
        export_npz(annotations, store, settings, Path(tmp))
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
            for path in sorted(Path(tmp).iterdir()):
                zf.write(path, path.name)
    return Response(buf.getvalue(), media_type="application/zip",
                    headers={"Content-Disposition": 'attachment; filename="flatcell-dataset.zip"'})
