"""Health (no key needed), who-am-I, and what pages need to draw as the server does."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import Response
from sqlalchemy import text

from backend.api.deps import CurrentUser, ReadSession, SettingsDep
from backend.api.schemas import RGB, AnnotatorPublic, Colours, Health, UiConfig
from flatcell import __version__, colours

router = APIRouter(tags=["system"])
FAVICON = Path(__file__).resolve().parents[1] / "static" / "favicon.ico"


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> Response:
    """The site's icon (also at /favicon.ico): browsers ask for it on every page."""
    return Response(FAVICON.read_bytes(), media_type="image/x-icon",
                    headers={"Cache-Control": "public, max-age=86400"})


@router.get("/health", response_model=Health)
def health(session: ReadSession) -> Health:
    session.execute(text("SELECT 1"))
    return Health(status="ok", database="ok", version=__version__)


@router.get("/auth/me", response_model=AnnotatorPublic)
def me(user: CurrentUser) -> object:
    return user


def _rgb(c: colours.RGB) -> RGB:
    return RGB(r=c[0], g=c[1], b=c[2])


@router.get("/config", response_model=UiConfig)
def ui_config(settings: SettingsDep, _: CurrentUser) -> UiConfig:
    """The image size, candidate grid and colours the pages draw with: one home for each, the
    settings and flatcell.colours, and no copies of them in the browser."""
    return UiConfig(
        image_size=settings.image_size, candidate_spacing_px=settings.candidate_spacing_px,
        center_band_px=settings.center_band_px,
        colours=Colours(left=_rgb(colours.LEFT_RGB), right=_rgb(colours.RIGHT_RGB),
                        pair_line=_rgb(colours.PAIR_LINE_RGB)))
