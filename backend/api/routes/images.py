"""Fabric images: upload (PNG/JPEG/BMP), list, read, and the working-resolution PNG."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Query, UploadFile
from fastapi.responses import FileResponse
from sqlalchemy import func, select

from backend.api.deps import Labeller, ReadSession, SettingsDep, StoreDep, Uploader, WriteSession
from backend.api.schemas import ImagePublic, ImageWithCandidates, ListOf, UploadedImage
from flatcell.db.models import Image
from flatcell.errors import InvalidInput, NotFound, TooLarge
from flatcell.ingest import ingest

router = APIRouter(prefix="/images", tags=["images"])


def image_public(image: Image, cls: type[ImagePublic] = ImagePublic, **extra: object) -> ImagePublic:
    fields = {name: getattr(image, name) for name in cls.model_fields if hasattr(image, name)}
    return cls.model_validate({**fields, "png_url": f"/api/images/{image.id}/png", **extra},
                              from_attributes=True)


@router.post("", status_code=201, response_model=ListOf[UploadedImage])
async def upload_images(
    session: WriteSession,
    store: StoreDep,
    settings: SettingsDep,
    _: Uploader,
    files: Annotated[list[UploadFile], File(description="PNG, JPEG or BMP images")],
    fabric: Annotated[str | None, Form(description="fabric type I–IV, if known")] = None,
) -> ListOf[UploadedImage]:
    """Add images to the labelling queue. All files are taken, or none: an error names the file."""
    if not files:
        raise InvalidInput("no files: send one or more images in the 'files' field")
    out = []
    for upload in files:
        name = upload.filename or "upload"
        data = await upload.read(settings.max_upload_bytes + 1)
        if len(data) > settings.max_upload_bytes:
            raise TooLarge(f"{name}: over the {settings.max_upload_bytes}-byte upload limit")
        image, created = ingest(session, store, data, settings, source="upload", name=name,
                                fabric_code=fabric)
        out.append(image_public(image, UploadedImage, created=created))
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
def get_image(session: ReadSession, _: Labeller, image_id: int) -> ImagePublic:
    return image_public(_get(session, image_id), ImageWithCandidates)


@router.get("/{image_id}/png", response_class=FileResponse)
def get_png(session: ReadSession, store: StoreDep, _: Labeller, image_id: int) -> FileResponse:
    """The working-resolution image. Content-addressed, so browsers may keep it."""
    path = store.image_path(_get(session, image_id).sha256)
    return FileResponse(path, media_type="image/png",
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})
