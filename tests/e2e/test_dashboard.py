"""A supervisor watches a flatten job in real headless Chromium: the jobs table and the trial
view follow the worker live, the embedded viser view draws the cell, a stored operation replays
in 3-D; a demonstrator is kept out."""

from __future__ import annotations

import re
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from playwright.sync_api import Browser, Page, expect

from backend.main import FRONTEND_DIST
from flatcell.config import Settings
from tests.e2e.browser import chromium, watch_csp
from tests.helpers import PATIENCE_S, client
from tests.worker.helpers import start_worker, stop

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]

PATIENT_MS = int(PATIENCE_S * 1000)  # for what should come at once, with a slow machine's room
LIVE_MS = PATIENT_MS  # a CPU worker: start-up, then ~3 s per trial
TRIALS = 2


def log_in(browser: Browser, server: str, key: str,
           blocked: list[str] | None = None) -> Page:
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    if blocked is not None:
        watch_csp(page, blocked)
    page.goto(server)
    page.fill("#key", key)
    page.press("#key", "Enter")
    return page


def table_and_cloth(png: bytes) -> tuple[float, float]:
    """Fractions of the view's lower middle (under viser's panel) that are dark table and
    bright cloth: an empty or unloaded canvas is all one colour."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    crop = img[int(0.4 * h): int(0.8 * h), int(0.3 * w): int(0.7 * w)]
    return float((crop < 70).mean()), float((crop > 170).mean())


def test_supervisor_follows_a_flatten_job_and_replays_an_operation(  # type: ignore[no-untyped-def]
        server: str, keys, settings: Settings, tmp_path: Path) -> None:
    assert (FRONTEND_DIST / "index.html").exists(), "build the frontend first: make build"
    log = tmp_path / "worker.log"
    worker = None
    try:
        with client(server, keys.supervisor) as sup, \
                chromium() as browser:
            blocked: list[str] = []
            page = log_in(browser, server, keys.supervisor, blocked)
            expect(page).to_have_url(re.compile(r"#/dashboard$"))
            page.evaluate("window.__sameDocument = true")  # gone if the page reloads
            expect(page.locator("#viewer-status")).to_have_text(
                "No worker with a 3D viewer is running")
            expect(page.locator("#table2 tbody")).to_have_text("No rows")
            # Its viewer sends 2 frames a second, not 30: this browser renders WebGL in
            # software, a frame as fast as they come, and at 30 it takes a whole core for as
            # long as the job runs. What is asserted (live, replay) does not depend on the rate.
            worker = start_worker(settings, log=log, env={"FLATCELL_VIEWER_FPS": "2"})
            # The worker registers its viewer; the panel finds it without a reload.
            frame = page.locator("section#viewer3d iframe#viewer")
            expect(frame).to_have_attribute("src", re.compile(r"^/viewer/[^/]+/t/v1\.[^/]+/$"),
                                            timeout=60_000)  # a viewer token in the path
            expect(page.locator("#live")).to_have_attribute("data-state", "open")

            r = sup.post("/api/jobs", json={"kind": "flatten", "params": {
                "policy": "random", "trials": TRIALS, "max_ops": 2, "seed_start": 40}})
            assert r.status_code == 202, r.text
            job_id = r.json()["id"]
            row = page.locator(f'table#jobs tr[data-job-id="{job_id}"]')
            expect(row.locator("td.progress")).to_have_text(f"0/{TRIALS}")
            expect(row.locator("td.status")).to_have_text("running", timeout=LIVE_MS)
            # The trial view follows the running job: a step arrives with both images drawn.
            first_step = page.locator("section#trial div.step").first
            expect(first_step.locator('canvas.before[data-loaded="1"]')).to_be_visible(
                timeout=LIVE_MS)
            after = first_step.locator("canvas.after")
            try:  # a busy 2-core machine: the page tries a failed image again, within seconds
                expect(after).to_have_attribute("data-loaded", "1", timeout=20_000)
            except AssertionError:
                raise AssertionError(
                    f"after image not drawn: {after.get_attribute('data-error')!r}") from None
            expect(row.locator("td.progress")).to_have_text(
                re.compile(rf"^[1-{TRIALS - 1}]/{TRIALS}$"), timeout=LIVE_MS)
            expect(row.locator("td.status")).to_have_text("succeeded", timeout=LIVE_MS)
            expect(row.locator("td.progress")).to_have_text(f"{TRIALS}/{TRIALS}")
            assert page.evaluate("window.__sameDocument") is True, "the page reloaded"

            trials = sup.get(f"/api/jobs/{job_id}/trials").json()["data"]
            assert len(trials) == TRIALS
            expect(page.locator("section#trial tr[data-trial-id]")).to_have_count(TRIALS)
            shown = int(page.locator("section#trial tr.selected").get_attribute(
                "data-trial-id") or 0)
            ops = next(t["operations"] for t in trials if t["id"] == shown)
            expect(page.locator("section#trial div.step")).to_have_count(ops)

            # The embedded viser view draws the cell with the cloth in the middle (of the scene's
            # canvas: viser's panel is docked beside it).
            # Waited for: the scene drawn (not a guessed pause, which a slow machine outlasts).
            scene = page.frame_locator("iframe#viewer").locator("canvas").first
            deadline = time.monotonic() + PATIENCE_S
            while True:
                png = scene.screenshot()
                dark, bright = table_and_cloth(png)
                if (dark > 0.2 and bright > 0.03) or time.monotonic() > deadline:
                    break
                page.wait_for_timeout(200)
            (tmp_path / "viewer.png").write_bytes(png)
            assert dark > 0.2 and bright > 0.03, \
                f"no cloth on the table ({dark:.2f} dark, {bright:.2f} bright): " \
                f"{tmp_path}/viewer.png"

            # One number for a trial: the table, the trial's title and replays all give its id.
            expect(page.locator("section#trial tr.selected td.trial-id")).to_have_text(str(shown))
            expect(page.locator("section#trial .trial-title")).to_have_text(
                re.compile(rf"^Trial {shown} · random"))
            # Replay the shown step in 3-D: the worker's viewer says so, then finishes it.
            viser = page.frame_locator("iframe#viewer")
            button = page.locator("section#trial button.replay").first
            step_index = button.get_attribute("data-step-index")
            button.click()
            status = page.locator("#viewer-status")
            expect(status).to_have_text(f"Replaying trial {shown} step {step_index}")
            banner = viser.get_by_text(
                re.compile(rf"^Replay trial {shown} step {step_index} · [\d.]+ / [\d.]+ s$"))
            # While it plays, viser's panel says what plays, not "Idle" (read in one go: a
            # step's replay lasts seconds).
            vf = next(f for f in page.frames if "/viewer/" in f.url)
            vf.wait_for_function("t => document.body.innerText.includes(t)", polling="raf",
                                 arg=f"Replay trial {shown} step {step_index} ·", timeout=20_000)
            text = vf.evaluate("() => document.body.innerText")
            assert f"Replaying trial {shown} step {step_index}" in text, text
            assert "waiting for a job" not in text, text
            expect(banner).to_be_hidden(timeout=30_000)
            assert f"replaying trial {shown}" in log.read_text()
            # The dashboard's line leaves "Replaying…" once the replay ended (the worker is idle:
            # its job did not change).
            live_line = re.compile(r"^Worker \S+ \((idle|running job \d+)\)$")
            expect(status).to_have_text(live_line, timeout=PATIENT_MS)
            expect(viser.get_by_text("waiting for a job")).to_be_visible()
            # And at once after "Back to live" in the viewer.
            page.locator("#replay-trial").click()
            expect(status).to_have_text(f"Replaying trial {shown}")
            # (Clicked from the page: the panel redraws at every replayed frame, so the button is
            # never "stable" for Playwright's click.)
            vf.wait_for_function("""() => {
                const b = [...document.querySelectorAll("button")]
                    .find((e) => e.innerText.includes("Back to live") && e.offsetParent);
                if (b) b.click();
                return !!b;
            }""", polling="raf", timeout=20_000)
            expect(status).to_have_text(live_line, timeout=PATIENT_MS)
            expect(viser.get_by_role("button", name="Back to live")).to_be_hidden()
            assert "Replaying" not in vf.evaluate("() => document.body.innerText")

            # An evaluation lands in Table 2 and Figure 14 when it ends; the filters narrow them.
            r = sup.post("/api/jobs", json={"kind": "evaluate", "params": {
                "policies": ["random", "wrinkle"], "fabrics": ["I", "II"], "seeds": 1,
                "max_ops": 1}})
            assert r.status_code == 202, r.text
            row = page.locator(f'table#jobs tr[data-job-id="{r.json()["id"]}"]')
            expect(row.locator("td.status")).to_have_text("succeeded", timeout=LIVE_MS)
            table2 = page.locator("table#table2 tbody tr[data-policy]")
            expect(table2).to_have_count(2)
            expect(table2.locator("td.trials")).to_have_text(["2", "2"])
            fabrics = page.locator("table#by-fabric thead th[data-fabric]")
            expect(fabrics).to_have_text(["I", "II"])
            page.select_option("#filter-fabric", "II")
            expect(fabrics).to_have_text(["II"])
            expect(table2.locator("td.trials")).to_have_text(["1", "1"])
            page.select_option("#filter-policy", "wrinkle")
            expect(table2).to_have_count(1)
            expect(table2.locator("td.policy")).to_have_text("wrinkle")
            assert page.evaluate("window.__sameDocument") is True, "the page reloaded"

            # At 1400×1000 (two columns) and at 1000×700 (one) nothing is clipped: every table
            # fits its panel, and the scene is not under viser's panel (docked beside it).
            for size in ({"width": 1400, "height": 1000}, {"width": 1000, "height": 700}):
                page.set_viewport_size(size)
                page.wait_for_function("w => window.innerWidth === w", arg=size["width"],
                                       timeout=PATIENT_MS)
                for wrap in page.locator("main.dashboard .table-wrap").all():
                    fits = wrap.evaluate(
                        "e => [e.scrollWidth, e.clientWidth, e.closest('section').id]")
                    assert fits[0] <= fits[1] + 1, \
                        f"at {size} the table of #{fits[2]} is clipped: {fits}"
            panel = page.locator("section#viewer3d").bounding_box()
            assert panel is not None and panel["x"] + panel["width"] <= 1000
            canvas = scene.bounding_box()
            controls = viser.get_by_text("Internal force (target").bounding_box()
            assert canvas and controls and controls["x"] >= canvas["x"] + canvas["width"] - 1, \
                (canvas, controls)
            # The dashboard and the embedded viewer work under their Content-Security-Policies.
            assert blocked == [], blocked
    finally:
        if worker is not None:
            stop(worker)


def test_a_demonstrator_has_no_dashboard(server: str, keys) -> None:  # type: ignore[no-untyped-def]
    with chromium() as browser:
        page = log_in(browser, server, keys.demonstrator)
        expect(page).to_have_url(re.compile(r"#/annotate$"))
        expect(page.locator("#nav-dashboard")).to_have_count(0)
        page.goto(server + "/#/dashboard")
        expect(page.locator("#forbidden")).to_have_text("The dashboard is for supervisors")
        expect(page.locator("#jobs")).to_have_count(0)
        assert page.request.post(server + "/api/viewer/session").status == 401  # no key header
