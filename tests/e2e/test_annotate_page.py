"""A demonstrator labels in real headless Chromium: clicks, keys, undo, skip, then the export."""

from __future__ import annotations

import re

import httpx
import pytest
from playwright.sync_api import Page, expect
from sqlalchemy import select

from backend.main import FRONTEND_DIST
from flatcell.db.models import Annotation, AnnotationKind
from flatcell.db.session import Database
from tests.backend.test_annotation_api import seed
from tests.e2e.browser import chromium, watch_csp
from tests.helpers import client

pytestmark = pytest.mark.e2e


def candidates(sup: httpx.Client, image_id: int) -> dict[str, list[dict]]:
    r = sup.get(f"/api/images/{image_id}")
    assert r.status_code == 200, r.text
    cands = r.json()["candidates"]
    return {side: [c for c in cands if c["side"] == side] for side in ("left", "right")}


def click_candidate(page: Page, cand: dict, jitter: float = 2.0) -> None:
    """Click near (not on) a candidate: the page must snap to it."""
    box = page.locator("#view").bounding_box()
    assert box is not None
    page.mouse.click(box["x"] + (cand["x"] + jitter) / 256 * box["width"],
                     box["y"] + (cand["y"] - jitter) / 256 * box["height"])


def shown_image(page: Page) -> int:
    expect(page.locator("#view")).to_have_attribute("data-image-id", re.compile(r"^\d+$"))
    return int(page.locator("#view").get_attribute("data-image-id") or 0)


def wait_for_new_image(page: Page, old: int) -> int:
    expect(page.locator("#view")).not_to_have_attribute("data-image-id", str(old))
    return shown_image(page)


def test_label_three_undo_one_skip_one(server: str, keys, db: Database, tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert (FRONTEND_DIST / "index.html").exists(), "build the frontend first: make build"
    with client(server, keys.supervisor) as sup:
        seed(sup, 5)
        with chromium() as browser:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            blocked = watch_csp(page)
            page.goto(server)
            page.fill("#key", "fc_wrong_key")
            page.press("#key", "Enter")
            expect(page.locator("#login-error")).to_have_text("unknown or revoked API key")
            page.fill("#key", keys.demonstrator)
            page.press("#key", "Enter")

            chosen: dict[int, tuple[int, int]] = {}
            view = page.locator("#view")
            image = shown_image(page)
            for n in range(3):
                c = candidates(sup, image)
                left, right = c["left"][n], c["right"][-1 - n]
                click_candidate(page, left)
                expect(view).to_have_attribute("data-left", str(left["id"]))
                click_candidate(page, c["right"][0])
                expect(view).to_have_attribute("data-right", str(c["right"][0]["id"]))
                page.keyboard.press("Backspace")  # removes the right point only
                expect(view).to_have_attribute("data-right", "")
                expect(view).to_have_attribute("data-left", str(left["id"]))
                click_candidate(page, right)
                expect(view).to_have_attribute("data-right", str(right["id"]))
                page.keyboard.press("Enter")
                chosen[image] = (left["id"], right["id"])
                image = wait_for_new_image(page, image)
            counts = page.locator("#counts")
            expect(counts).to_have_attribute("data-labelled", "3")

            third = list(chosen)[-1]
            page.keyboard.press("Backspace")  # no points on screen: undo the last submission
            assert wait_for_new_image(page, image) == third
            page.keyboard.press("s")
            expect(page.locator("#skipbar")).to_be_visible()
            page.keyboard.press("1")  # "folded over"
            after_skip = wait_for_new_image(page, third)
            assert after_skip == image  # the prefetched image comes back next
            expect(counts).to_have_attribute("data-skipped", "1")
            expect(counts).to_have_attribute("data-labelled", "2")
            page.screenshot(path=str(tmp_path / "annotate.png"))
            assert blocked == [], blocked  # the page works under its Content-Security-Policy

        with db.session() as s:
            rows = list(s.scalars(select(Annotation).order_by(Annotation.id)))
        live = [(a.image_id, a.kind, a.left_candidate_id, a.right_candidate_id)
                for a in rows if a.undone_at is None]
        first, second = list(chosen)[:2]
        assert live == [
            (first, AnnotationKind.label, *chosen[first]),
            (second, AnnotationKind.label, *chosen[second]),
            (third, AnnotationKind.skip, None, None),
        ]
        undone = [a for a in rows if a.undone_at is not None]
        assert [(a.image_id, a.kind) for a in undone] == [(third, AnnotationKind.label)]
        assert all(a.lead_time_s and a.lead_time_s > 0 for a in rows)
        skip = next(a for a in rows if a.kind == AnnotationKind.skip)
        assert skip.skip_reason == "folded over"

        coco = sup.get("/api/export/coco").json()
        assert [(a["image_id"]) for a in coco["annotations"]] == [first, second]
