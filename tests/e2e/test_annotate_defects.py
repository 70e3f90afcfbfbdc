"""In Chromium: what the annotate page got wrong before issue 14 — the header counts after an
undo, what Backspace undoes, new images after "Nothing left", a portrait window."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect

from backend.main import FRONTEND_DIST
from tests.backend.test_annotation_api import seed
from tests.backend.test_images_api import upload
from tests.e2e.browser import chromium
from tests.e2e.test_annotate_page import (
    candidates,
    click_candidate,
    shown_image,
    wait_for_new_image,
)
from tests.helpers import client, fabric_png

pytestmark = pytest.mark.e2e


def test_undo_counts_backspace_nothing_left_and_a_portrait_window(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    assert (FRONTEND_DIST / "index.html").exists(), "build the frontend first: make build"
    with client(server, keys.supervisor) as sup:
        seed(sup, 1)
        with chromium() as browser:
            page = browser.new_page(viewport={"width": 800, "height": 1000})
            page.goto(server)
            page.fill("#key", keys.demonstrator)
            page.press("#key", "Enter")
            view, counts = page.locator("#view"), page.locator("#counts")
            status = page.locator("#status")
            # portrait: the sidebar is on screen, under the image, with the arms hint
            for q in ("#status", "#submit", "#arms"):
                box = page.locator(q).bounding_box()
                assert box is not None, q
                assert box["x"] + box["width"] <= 800 and box["y"] + box["height"] <= 1000, q
            expect(page.locator("#arms")).to_contain_text("Left arm")

            image = shown_image(page)
            c = candidates(sup, image)
            left, right = c["left"][0], c["right"][-1]
            click_candidate(page, left)
            click_candidate(page, right)
            page.keyboard.press("Enter")
            expect(status).to_contain_text("Nothing left to label")
            expect(counts).to_have_attribute("data-labelled", "1")
            expect(counts).to_have_attribute("data-remaining", "0")
            expect(page.locator("#submit")).to_be_disabled()
            expect(page.locator("#skip")).to_be_disabled()

            page.keyboard.press("Backspace")  # undo: says what, counts follow, points come back
            expect(status).to_contain_text(f"Undone your label of image {image}")
            expect(counts).to_have_attribute("data-labelled", "0")
            expect(counts).to_have_attribute("data-remaining", "1")
            expect(view).to_have_attribute("data-left", str(left["id"]))
            expect(view).to_have_attribute("data-right", str(right["id"]))
            page.keyboard.press("Backspace")  # removes a point, not another undo
            expect(view).to_have_attribute("data-right", "")
            expect(view).to_have_attribute("data-left", str(left["id"]))
            click_candidate(page, right)
            page.keyboard.press("Enter")
            expect(status).to_contain_text("Nothing left to label")

            # a new image (an upload, a generate job) shows up without a reload
            r = upload(sup, ("new.png", fabric_png(500)))  # not seed(): its bytes are the first's
            assert r.status_code == 201, r.text
            new = r.json()["data"][0]["id"]
            assert wait_for_new_image(page, 0) == new
            expect(page.locator("#submit")).to_be_enabled()
