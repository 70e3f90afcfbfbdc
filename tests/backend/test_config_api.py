"""GET /api/config: the pages draw with the server's image size and colours, not copies."""

from __future__ import annotations

import httpx

from flatcell import colours
from flatcell.config import Settings


def test_config_is_the_settings_and_the_core_colours(as_role: dict[str, httpx.Client],
                                                     settings: Settings) -> None:
    for role in ("demonstrator", "supervisor", "client"):
        r = as_role[role].get("/api/config")
        assert r.status_code == 200, r.text
    body = r.json()
    assert body["image_size"] == settings.image_size == 256
    assert (body["candidate_spacing_px"], body["center_band_px"]) == (
        settings.candidate_spacing_px, settings.center_band_px)
    rgb = {k: (v["r"], v["g"], v["b"]) for k, v in body["colours"].items()}
    assert rgb == {"left": colours.LEFT_RGB, "right": colours.RIGHT_RGB,
                   "pair_line": colours.PAIR_LINE_RGB}
    assert rgb["left"] == (0, 200, 0) and rgb["right"] == (220, 0, 0)  # the paper's
    assert as_role["anonymous"].get("/api/config").status_code == 401
