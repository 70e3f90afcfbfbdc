"""A supervisor works from the dashboard's pages in real headless Chromium: starts and cancels
jobs from the generated "New job" form, uploads images, reviews labels from the keyboard,
exports; an admin manages keys."""

from __future__ import annotations

import base64
import json
import re
import zipfile
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect

from backend.main import FRONTEND_DIST
from flatcell.db.models import PolicyVersion, Trial
from tests.backend.test_annotation_api import label, nxt, seed
from tests.e2e.browser import chromium, watch_csp
from tests.helpers import PATIENCE_S, client, fabric_png
from tests.worker.helpers import wait_for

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


def test_start_refuse_follow_and_cancel_jobs_from_the_form(server: str, keys, db) -> None:  # type: ignore[no-untyped-def]
    with db.session(write=True) as s:  # a trained policy, as a train job registers it
        s.add(PolicyVersion(name="demo", version=1, checkpoint="models/demo-1.pt", config={}))
    with client(server, keys.supervisor) as sup, \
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
        assert "learned/demo@1" in names
        expect(form.locator('input[data-group="policies"][value="learned/demo@1"]')).to_have_count(1)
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
        # The error clears as the request leaves: wait for the job itself, not a moment.
        jobs = wait_for(lambda: sup.get("/api/jobs").json()["data"] or None, PATIENCE_S,
                        "the job the form created")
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


DROP_FILES = """([files]) => {
  const dt = new DataTransfer();
  for (const [name, type, b64] of files) {
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    dt.items.add(new File([bytes], name, { type }));
  }
  return dt;
}"""


def drop(page: Page, selector: str, files: list[tuple[str, str, bytes]]) -> None:
    """Drop files on an element as a drag from the desktop would (a real DataTransfer)."""
    payload = [[n, t, base64.b64encode(b).decode()] for n, t, b in files]
    dt = page.evaluate_handle(DROP_FILES, [payload])
    page.dispatch_event(selector, "dragover", {"dataTransfer": dt})
    page.dispatch_event(selector, "drop", {"dataTransfer": dt})


def test_upload_by_drag_and_drop_with_a_result_per_file(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with client(server, keys.supervisor) as sup, \
            chromium() as browser:
        old = fabric_png(7)
        r = sup.post("/api/images", files=[("files", ("earlier.png", old, "image/png"))])
        assert r.status_code == 201, r.text
        old_id = r.json()["data"][0]["id"]
        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)
        page.click("#nav-data")
        expect(page).to_have_url(re.compile(r"#/data$"))
        drop(page, "#drop", [("new.png", "image/png", fabric_png(8)),
                             ("again.png", "image/png", old),
                             ("notes.txt", "text/plain", b"not an image, just words\n")])
        expect(page.locator("#upload-summary")).to_have_text(
            "1 added, 1 already there, 1 refused", timeout=30_000)
        results = page.locator("#upload-results li")
        expect(results).to_have_count(3)
        added = page.locator('#upload-results li[data-name="new.png"]')
        expect(added).to_have_attribute("data-outcome", "added")
        new_id = int(added.get_attribute("data-image-id") or 0)
        expect(added.locator(".result")).to_have_text(f"added as image {new_id}")
        dup = page.locator('#upload-results li[data-name="again.png"]')
        expect(dup).to_have_attribute("data-outcome", "duplicate")
        expect(dup.locator(".result")).to_have_text(f"already there (image {old_id})")
        bad = page.locator('#upload-results li[data-name="notes.txt"]')
        expect(bad).to_have_attribute("data-outcome", "refused")
        expect(bad.locator(".name")).to_have_text("notes.txt")
        expect(bad.locator(".result")).to_contain_text("refused: ")
        expect(bad.locator(".result")).not_to_contain_text("notes.txt")  # its line names it once
        # The server holds the two images, not the text file.
        images = sup.get("/api/images").json()
        assert images["count"] == 2
        assert {i["id"] for i in images["data"]} == {old_id, new_id}
        assert blocked == [], blocked


def test_review_two_labels_from_the_keyboard_and_export(server: str, keys, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    with client(server, keys.supervisor) as sup, \
            client(server, keys.demonstrator) as demo, \
            chromium() as browser:
        seed(sup, 3)
        made = []
        for _ in range(3):
            r = label(demo, nxt(demo)["task"], lead_time_s=1.5)
            assert r.status_code in (200, 201), r.text
            made.append(r.json()["id"])
        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)
        page.click("#nav-review")
        expect(page).to_have_url(re.compile(r"#/review$"))
        cards = page.locator("#review-grid .review-card")
        expect(cards).to_have_count(3)
        # Each card draws the image with both points and names its annotator.
        expect(cards.locator("canvas[data-loaded='1']")).to_have_count(3)
        expect(cards.first.locator(".who")).to_have_text("dee")
        expect(page.locator("#filter-annotator option")).to_have_text(
            ["everyone", "dee (3 to review)"])
        first, second = made[0], made[1]
        expect(cards.first).to_have_class(re.compile(r"\bcurrent\b"))
        # A accepts the first and moves on; N, a note, Enter, then R rejects the second.
        page.keyboard.press("a")
        card1 = page.locator(f'.review-card[data-annotation-id="{first}"]')
        expect(card1).to_have_attribute("data-review", "accepted")
        card2 = page.locator(f'.review-card[data-annotation-id="{second}"]')
        expect(card2).to_have_class(re.compile(r"\bcurrent\b"))
        page.keyboard.press("n")
        expect(page.locator("#review-note")).to_be_focused()
        page.keyboard.type("points off the cloth")
        page.keyboard.press("Enter")
        page.keyboard.press("r")
        expect(card2).to_have_attribute("data-review", "rejected")
        expect(card2.locator(".review-note")).to_have_text("points off the cloth")
        # Arrows move back; the third is left alone.
        page.keyboard.press("ArrowLeft")
        expect(card2).to_have_class(re.compile(r"\bcurrent\b"))
        got = {a["id"]: a for a in sup.get("/api/annotations").json()["data"]}
        assert got[first]["review"] == "accepted" and got[first]["review_note"] is None
        assert got[second]["review"] == "rejected"
        assert got[second]["review_note"] == "points off the cloth"
        assert got[made[2]]["review"] == "pending"
        # "Not yet reviewed" now shows only the third.
        page.reload()
        expect(cards).to_have_count(1)
        expect(cards.first).to_have_attribute("data-annotation-id", str(made[2]))
        page.uncheck("#filter-pending")
        expect(cards).to_have_count(3)

        # The export buttons: COCO and NPZ hold the accepted and the pending label, not the
        # rejected one.
        page.click("#nav-data")
        with page.expect_download() as d:
            page.click("#export-coco")
        coco = json.loads(Path(d.value.path()).read_text())
        ids = sorted(a["id"] for a in coco["annotations"])
        assert ids == sorted([first, made[2]]), ids
        with page.expect_download() as d:
            page.click("#export-npz")
        assert d.value.suggested_filename == "flatcell-dataset.zip"
        with zipfile.ZipFile(d.value.path()) as zf:
            index = json.loads(zf.read("index.json"))
        assert len(index) == 2, index
        expect(page.locator("#export-status")).to_contain_text("Saved flatcell-dataset.zip")
        assert blocked == [], blocked


def test_admin_creates_sees_once_and_revokes_a_key(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with chromium() as browser:
        blocked: list[str] = []
        page = log_in(browser, server, keys.admin, blocked)
        page.click("#nav-keys")
        expect(page).to_have_url(re.compile(r"#/keys$"))
        rows = page.locator("#keys tbody tr")
        expect(rows).to_have_count(5)  # the fixture's keys
        # The admin's own key has been used (this page), the others never.
        def named(name: str):  # type: ignore[no-untyped-def]
            return rows.filter(has=page.locator("td.name", has_text=re.compile(f"^{name}$")))

        expect(named("ada").locator(".last-used")).not_to_have_text("never")
        expect(named("dee").locator(".last-used")).to_have_text("never")
        page.fill("#key-name", "newbie")
        page.select_option("#key-role", "demonstrator")
        page.click("#key-create")
        value = page.locator("#key-once-value")
        expect(value).to_have_value(re.compile(r"^fc_[0-9a-f]{8}_"))
        key = value.input_value()
        prefix = key.split("_")[1]
        expect(rows).to_have_count(6)
        row = page.locator(f'#keys tr[data-prefix="{prefix}"]')
        expect(row.locator(".name")).to_have_text("newbie")
        expect(row.locator(".role")).to_have_text("demonstrator")
        warning = page.locator("#key-warning")
        expect(warning).to_be_hidden()  # a new name: nothing to warn about
        with client(server, key) as c:
            assert c.get("/api/auth/me").json()["name"] == "newbie"
        page.click("#key-done")
        expect(value).to_be_hidden()
        assert key not in page.content()  # shown once
        # A second key for the same name is made (replacing a key without a gap), but never
        # silently: the page says the name already has a live key, and which.
        page.fill("#key-name", "newbie")
        page.select_option("#key-role", "demonstrator")
        page.click("#key-create")
        expect(warning).to_be_visible()
        expect(warning).to_contain_text(f"newbie already has a live key (fc_{prefix}_…)")
        expect(warning).to_contain_text("revoke")
        second = value.input_value()
        assert second != key and second.startswith("fc_")
        expect(rows).to_have_count(7)
        page.click("#key-done")
        row.locator("button.revoke").click()
        expect(row.locator("button.revoke")).to_have_text("Really revoke?")
        row.locator("button.revoke").click()
        expect(row).to_have_attribute("data-state", "revoked")
        with client(server, key) as c:
            assert c.get("/api/auth/me").status_code == 401
        # A supervisor has no keys page.
        page2 = log_in(browser, server, keys.supervisor, blocked)
        expect(page2.locator("#nav-keys")).to_have_count(0)
        page2.goto(server + "/#/keys")
        expect(page2.locator("#forbidden")).to_have_text("The keys page is for admins")
        assert blocked == [], blocked


def test_a_fresh_dashboard_opens_on_the_newest_job_with_trials(server: str, keys, db) -> None:  # type: ignore[no-untyped-def]
    with client(server, keys.supervisor) as sup, \
            chromium() as browser:
        flatten = sup.post("/api/jobs", json={"kind": "flatten", "params": {
            "policy": "random", "trials": 1}}).json()["id"]
        sup.post(f"/api/jobs/{flatten}/cancel")
        with db.session(write=True) as s:  # what a worker would have written
            s.add(Trial(job_id=flatten, index=0, policy="random", policy_version="1",
                        fabric="I", tier="buckles", seed=0, initial_coverage=0.6, status="done",
                        operations=0))
        newer = sup.post("/api/jobs", json={"kind": "generate", "params": {"count": 1}}).json()
        sup.post(f"/api/jobs/{newer['id']}/cancel")
        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)
        expect(page.locator("section#trial")).to_have_attribute("data-job-id", str(flatten))
        expect(page.locator("section#trial tr[data-trial-id]")).to_have_count(1)
        expect(page.locator(f'table#jobs tr[data-job-id="{newer["id"]}"]')).not_to_have_class(
            re.compile(r"\bselected\b"))
        assert blocked == [], blocked


def test_the_stop_button_stops_the_cells_and_says_who(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with client(server, keys.supervisor) as sup, \
            chromium() as browser:
        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)
        button = page.locator("#stop-cells")
        expect(button).to_be_visible()
        button.click()
        expect(page.locator("#stop-status")).to_contain_text(
            "Stop sent to no running worker by sam")
        stops = sup.get("/api/cells/stops").json()
        assert stops["count"] == 1 and stops["data"][0]["created_by"] == "sam"
        assert stops["data"][0]["reason"] == "the dashboard's Stop button"
        assert blocked == []
