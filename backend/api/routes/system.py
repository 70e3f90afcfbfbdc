"""Health (no key needed) and who-am-I."""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy import text

from backend.api.deps import CurrentUser, ReadSession
from backend.api.schemas import AnnotatorPublic, Health
from flatcell import __version__

router = APIRouter(tags=["system"])


@router.get("/health", response_model=Health)
def health(session: ReadSession) -> Health:
    session.execute(text("SELECT 1"))
    return Health(status="ok", database="ok", version=__version__)


@router.get("/auth/me", response_model=AnnotatorPublic)
def me(user: CurrentUser) -> object:
    return user
