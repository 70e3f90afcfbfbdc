"""A supervisor works from the dashboard's pages in real headless Chromium: starts and cancels
jobs from the generated "New job" form, uploads images, reviews labels from the keyboard,
exports; an admin manages keys."""

from __future__ import annotations

import re

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from backend.main import FRONTEND_DIST
from tests.e2e.browser import chromium, watch_csp

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(120)]


def log_in(browser: Browser, server: str, key: str, blocked: list[str],
           size: tuple[int, int] = (1400, 1000)) -> Page:
    assert (FRONTEND_DIST / "index.html").exists(), "build the frontend first: make build"
    page = browser.new_page(viewport={"width": size[0], "height": size[1]})
    watch_csp(page, blocked)
    page.goto(server)
    page.fill("#key", key)
    page.press("#key", "Enter")
    return page


def test_start_refuse_follow_and_cancel_jobs_from_the_form(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with httpx.Client(base_url=server, headers={"X-API-Key": keys.supervisor}) as sup, \
            chromium() as browser:
        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)
        expect(page).to_have_url(re.compile(r"#/dashboard$"))
        page.click("#new-job-box > summary")
        # Every kind the API knows is offered (none is internal today).
        kinds = [k["kind"] for k in sup.get("/api/job-kinds").json()["data"]
                 if not k["internal"]]
        expect(page.locator("#new-job-kind option")).to_have_count(len(kinds))
        page.select_option("#new-job-kind", "evaluate")
        form = page.locator("#new-job")
        # The schema's defaults and limits: max_ops 10 (1–100), seed_list table2, fabric I.
        expect(form.locator('[data-path="max_ops"]')).to_have_value("10")
        expect(form.locator('[data-path="max_ops"]').locator("xpath=..")).to_contain_text("1–100")
        expect(form.locator('[data-path="seed_list"]')).to_have_value("table2")
        expect(form.locator('input[data-group="fabrics"][value="I"]')).to_be_checked()
        # Policies come from GET /api/policies.
        offered = form.locator('input[data-group="policies"]')
        names = [p["name"] for p in sup.get("/api/policies").json()["data"]]
        expect(offered).to_have_count(len(names))
        form.locator('input[data-group="policies"][value="random"]').check()

        # A refused value: the server's 422 message shows inline and no job is made.
        form.locator('[data-path="seeds"]').fill("0")
        page.click("#new-job-submit")
        error = page.locator("#new-job-error")
        expect(error).to_contain_text("seeds: Input should be greater than or equal to 1")
        expect(form.locator('.jf-field.invalid [data-path="seeds"]')).to_have_count(1)
        assert sup.get("/api/jobs").json()["count"] == 0

        # A valid one is created, selected and followed at once.
        form.locator('[data-path="seeds"]').fill("2")
        form.locator('[data-path="max_ops"]').fill("3")
        page.click("#new-job-submit")
        expect(error).to_have_text("")
        jobs = sup.get("/api/jobs").json()["data"]
        assert len(jobs) == 1
        first = jobs[0]
        assert first["kind"] == "evaluate"
        assert first["params"]["policies"] == ["random"]
        assert first["params"]["seeds"] == 2 and first["params"]["max_ops"] == 3
        assert first["params"]["fabrics"] == ["I"] and first["params"]["seed_list"] == "table2"
        row = page.locator(f'table#jobs tr[data-job-id="{first["id"]}"]')
        expect(row).to_have_class(re.compile(r"\bselected\b"))
        expect(page.locator("section#trial")).to_have_attribute("data-job-id", str(first["id"]))
        expect(page.locator("#trial-job")).to_have_text(f"job {first['id']} · evaluate")

        # Another (a flatten job), then cancel it from its row; the first stays queued.
        page.select_option("#new-job-kind", "flatten")
        form.locator('[data-path="policy"]').select_option("wrinkle")
        form.locator('[data-path="trials"]').fill("3")
        page.click("#new-job-submit")
        expect(page.locator("table#jobs tbody tr")).to_have_count(2)
        second = sup.get("/api/jobs").json()["data"][0]
        assert second["kind"] == "flatten" and second["params"]["trials"] == 3
        row2 = page.locator(f'table#jobs tr[data-job-id="{second["id"]}"]')
        expect(row2).to_have_class(re.compile(r"\bselected\b"))
        row2.locator("button.cancel").click()
        expect(row2.locator("td.status")).to_have_text("cancelled")
        expect(row2.locator("button.cancel")).to_be_hidden()
        assert sup.get(f"/api/jobs/{second['id']}").json()["status"] == "cancelled"
        assert sup.get(f"/api/jobs/{first['id']}").json()["status"] == "queued"
        expect(row.locator("button.cancel")).to_be_visible()
        assert blocked == [], blocked
