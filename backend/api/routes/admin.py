"""Administration: annotators and their API keys."""

from __future__ import annotations

from fastapi import APIRouter, Request
from sqlalchemy import select
from sqlalchemy.orm import selectinload

from backend.api.deps import Admin, DatabaseDep, ReadSession
from backend.api.errors import errors
from backend.api.params import NamePath
from backend.api.schemas import AnnotatorPublic, KeyCreate, KeyCreated, KeyPublic, ListOf
from flatcell.auth import create_key, revoke_key
from flatcell.db.models import Annotator, ApiKey

router = APIRouter(prefix="/admin", tags=["admin"])


@router.post("/keys", status_code=201, response_model=KeyCreated, responses=errors(409))
def new_key(db: DatabaseDep, _: Admin, body: KeyCreate) -> KeyCreated:
    """Create an annotator (if new) and a key for it. The key is shown only in this response.

    A name that exists already (with the same role; another role is a 409) gets one more key
    of the same person: that is how a key is replaced without a gap (create, switch, revoke the
    old). The answer lists the name's other live keys in other_live_keys, so a second key made
    by mistake (two people given one name) is seen at once."""
    with db.session(write=True) as session:
        annotator, key = create_key(session, body.name, body.role)
        prefix = key.split("_")[1]
        others = session.scalars(select(ApiKey.prefix).where(
            ApiKey.annotator_id == annotator.id, ApiKey.revoked_at.is_(None),
            ApiKey.prefix != prefix).order_by(ApiKey.id))
        return KeyCreated(annotator=AnnotatorPublic.model_validate(annotator), key=key,
                          prefix=prefix, other_live_keys=list(others))


@router.get("/keys", response_model=ListOf[KeyPublic])
def list_keys(session: ReadSession, _: Admin) -> object:
    """Every key, newest first: its prefix, owner and role, when it was created, last used
    (to the minute) and revoked."""
    rows = list(session.scalars(select(ApiKey).options(selectinload(ApiKey.annotator))
                                .order_by(ApiKey.id.desc())))
    return ListOf[KeyPublic](data=[KeyPublic.model_validate(r) for r in rows], count=len(rows))


@router.post("/keys/{prefix}/revoke", status_code=204)
def revoke(request: Request, db: DatabaseDep, _: Admin, prefix: NamePath) -> None:
    """Revoke a key: at once in this process, within a few seconds in other API processes."""
    with db.session(write=True) as session:
        revoke_key(session, prefix)
    request.app.state.key_cache.clear()


@router.get("/annotators", response_model=ListOf[AnnotatorPublic])
def annotators(session: ReadSession, _: Admin) -> object:
    rows = list(session.scalars(select(Annotator).order_by(Annotator.id)))
    return ListOf[AnnotatorPublic](data=[AnnotatorPublic.model_validate(r) for r in rows],
                                   count=len(rows))
