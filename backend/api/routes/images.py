"""Fabric images: upload (PNG/JPEG/BMP), list, read, and the working-resolution PNG."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Query, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from sqlalchemy import func, select

from backend.api.deps import (
    CandidateCache,
    DatabaseDep,
    Labeller,
    ReadSession,
    SettingsDep,
    StoreDep,
    Uploader,
)
from backend.api.schemas import (
    CandidatePublic,
    ImagePublic,
    ImageWithCandidates,
    ListOf,
    UploadedImage,
)
from flatcell.db.models import Image
from flatcell.errors import InvalidInput, NotFound, TooLarge
from flatcell.ingest import ingest

router = APIRouter(prefix="/images", tags=["images"])


def image_public(image: Image, cls: type[ImagePublic] = ImagePublic,
                 **extra: object) -> ImagePublic:
    fields = {name: getattr(image, name) for name in ImagePublic.model_fields
              if name != "png_url"}
    return cls.model_validate({**fields, "png_url": f"/api/images/{image.id}/png", **extra})


def with_candidates(image: Image, cache: CandidateCache) -> ImageWithCandidates:
    """The image and its candidates; candidates never change, so they are cached."""
    cands = cache.get_or_load(
        image.id, lambda: [CandidatePublic.model_validate(c) for c in image.candidates])
    return image_public(image, ImageWithCandidates, candidates=cands)  # type: ignore[return-value]


@router.post("", status_code=201, response_model=ListOf[UploadedImage])
async def upload_images(
    db: DatabaseDep,
    store: StoreDep,
    settings: SettingsDep,
    _: Uploader,
    files: Annotated[list[UploadFile], File(description="PNG, JPEG or BMP images")],
    fabric: Annotated[str | None, Form(description="fabric type I–IV, if known")] = None,
) -> ListOf[UploadedImage]:
    """Add images to the labelling queue. All files are taken, or none: an error names the file."""
    if not files:
        raise InvalidInput("no files: send one or more images in the 'files' field")
    blobs = []
    for upload in files:
        name = upload.filename or "upload"
        data = await upload.read(settings.max_upload_bytes + 1)
        if len(data) > settings.max_upload_bytes:
            raise TooLarge(f"{name}: over the {settings.max_upload_bytes}-byte upload limit")
        blobs.append((name, data))

    def ingest_all() -> list[UploadedImage]:
        with db.session(write=True) as session:
            out = []
            for name, data in blobs:
                image, created = ingest(session, store, data, settings, source="upload",
                                        name=name, fabric_code=fabric)
                out.append(image_public(image, UploadedImage, created=created))
            return out  # type: ignore[return-value]

    out = await run_in_threadpool(ingest_all)  # decoding and segmenting are CPU work
    return ListOf(data=out, count=len(out))


@router.get("", response_model=ListOf[ImagePublic])
def list_images(
    session: ReadSession,
    _: Uploader,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> ListOf[ImagePublic]:
    rows = session.scalars(select(Image).order_by(Image.id).offset(offset).limit(limit))
    count = session.scalar(select(func.count(Image.id))) or 0
    return ListOf(data=[image_public(r) for r in rows], count=count)


def _get(session: ReadSession, image_id: int) -> Image:
    image = session.get(Image, image_id)
    if image is None:
        raise NotFound(f"image {image_id} does not exist")
    return image


@router.get("/{image_id}", response_model=ImageWithCandidates)
def get_image(session: ReadSession, cache: CandidateCache, _: Labeller,
              image_id: int) -> ImagePublic:
    return with_candidates(_get(session, image_id), cache)


@router.get("/{image_id}/png", response_class=FileResponse)
def get_png(session: ReadSession, store: StoreDep, _: Labeller, image_id: int) -> FileResponse:
    """The working-resolution image. Content-addressed, so browsers may keep it."""
    path = store.image_path(_get(session, image_id).sha256)
    return FileResponse(path, media_type="image/png",
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})
