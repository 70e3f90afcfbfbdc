"""Fabric images: upload (PNG/JPEG/BMP), list, read, and the working-resolution PNG."""

from __future__ import annotations

from typing import Annotated, cast

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.api.deps import (
    CandidateCache,
    DatabaseDep,
    Labeller,
    ReadSession,
    SettingsDep,
    StoreDep,
    Uploader,
)
from backend.api.errors import PNG
from backend.api.params import IdPath, Offset
from backend.api.schemas import (
    CandidatePublic,
    ImagePublic,
    ImageWithCandidates,
    ListOf,
    UploadedImage,
)
from backend.api.uploads import read_upload_form
from flatcell.db.models import Candidate, Image, Role
from flatcell.errors import InvalidInput, NotFound
from flatcell.ingest import ingest_batch

router = APIRouter(prefix="/images", tags=["images"])


def image_public(image: Image, cls: type[ImagePublic] = ImagePublic,
                 **extra: object) -> ImagePublic:
    fields = {name: getattr(image, name) for name in ImagePublic.model_fields
              if name != "png_url"}
    return cls.model_validate({**fields, "png_url": f"/api/images/{image.id}/png", **extra})


def candidates_of(session: Session, image_id: int, cache: CandidateCache
                  ) -> list[CandidatePublic]:
    """An image's candidates in id order; they never change after ingest, so they are cached
    (a miss reads four columns, no ORM objects)."""
    def load() -> list[CandidatePublic]:
        rows = session.execute(select(Candidate.id, Candidate.x, Candidate.y, Candidate.side)
                               .where(Candidate.image_id == image_id).order_by(Candidate.id))
        return [CandidatePublic(id=i, x=x, y=y, side=side) for i, x, y, side in rows]

    return cache.get_or_load(image_id, load)


def with_candidates(session: Session, image: Image, cache: CandidateCache
                    ) -> ImageWithCandidates:
    """The image and its candidates, read in ``session``: the image row may come from another
    session, closed (a write transaction's, committed: its candidates are no write's work)."""
    cands = candidates_of(session, image.id, cache)
    return image_public(image, ImageWithCandidates, candidates=cands)  # type: ignore[return-value]


UPLOAD_BODY = {"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
    "type": "object", "required": ["files"], "properties": {
        "files": {"type": "array", "items": {"type": "string", "format": "binary"},
                  "description": "PNG, JPEG or BMP images"},
        "fabric": {"type": "string", "description": "fabric type I–IV, if known"},
    }}}}}}


@router.post("", status_code=201, response_model=ListOf[UploadedImage],
             openapi_extra=UPLOAD_BODY)
async def upload_images(
    request: Request,
    db: DatabaseDep,
    store: StoreDep,
    settings: SettingsDep,
    _: Uploader,
) -> ListOf[UploadedImage]:
    """Add images to the labelling queue. All files are taken, or none: an error names the file.

    The body (multipart: ``files``, optional ``fabric``) is read only once the key is checked,
    streamed to temporary files; past FLATCELL_MAX_UPLOAD_REQUEST_BYTES in all,
    FLATCELL_MAX_UPLOAD_BYTES in one file or FLATCELL_MAX_UPLOAD_FILES files it is refused (413)
    as soon as the count passes the limit.
    """
    async with read_upload_form(
        request, max_files=settings.max_upload_files, max_file_bytes=settings.max_upload_bytes,
        max_request_bytes=settings.max_upload_request_bytes,
    ) as form:
        files = form.files_in("files")
        if not files:
            raise InvalidInput("no files: send one or more images in the 'files' field "
                               "(multipart/form-data)")
        for upload in files:
            if "\x00" in upload.name:  # stored as the original name; PostgreSQL refuses NUL
                raise InvalidInput(
                    f"{upload.name!r}: a file name must not contain NUL characters (\\x00)")
        fabric = form.fields.get("fabric") or None

        def present(image: Image, created: bool) -> UploadedImage:
            return cast(UploadedImage, image_public(image, UploadedImage, created=created))

        def ingest_all() -> list[UploadedImage]:
            return ingest_batch(db, store, [(f.name, f.file) for f in files], settings, present,
                                source="upload", fabric_code=fabric)

        out = await run_in_threadpool(ingest_all)  # decoding and segmenting are CPU work
    return ListOf(data=out, count=len(out))


@router.get("", response_model=ListOf[ImagePublic])
def list_images(
    session: ReadSession,
    user: Uploader,
    offset: Offset = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> ListOf[ImagePublic]:
    """The images, oldest first. A client key sees no upload's original file name
    (original_name: null): a name is the uploader's, and an image does not record who
    uploaded it; the answer to an upload names its own files."""
    rows = session.scalars(select(Image).order_by(Image.id).offset(offset).limit(limit))
    count = session.scalar(select(func.count(Image.id))) or 0
    names = user.role != Role.client
    return ListOf(data=[image_public(r) if names else image_public(r, original_name=None)
                        for r in rows], count=count)


def _get(session: ReadSession, image_id: int) -> Image:
    image = session.get(Image, image_id)
    if image is None:
        raise NotFound(f"image {image_id} does not exist")
    return image


@router.get("/{image_id}", response_model=ImageWithCandidates)
def get_image(session: ReadSession, cache: CandidateCache, _: Labeller,
              image_id: IdPath) -> ImagePublic:
    return with_candidates(session, _get(session, image_id), cache)


@router.get("/{image_id}/png", response_class=FileResponse, responses=PNG)
def get_png(session: ReadSession, store: StoreDep, _: Labeller,
            image_id: IdPath) -> FileResponse:
    """The working-resolution image. Content-addressed, so browsers may keep it."""
    path = store.image_path(_get(session, image_id).sha256)
    if not path.is_file():  # the row outlived its file (deleted by hand, a lost volume)
        raise NotFound(f"image {image_id}'s file is missing from the store")
    return FileResponse(path, media_type="image/png",
                        headers={"Cache-Control": "private, max-age=31536000, immutable"})
