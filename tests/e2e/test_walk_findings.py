"""In Chromium, what a three-user walk found (issue 22) and the mask outline (issue 21): the
annotate page with a suggestion on screen (one Backspace undoes, the result panel does not say
"executed" while it waits, the outline over the image and its toggle); the dashboard at 1,400 px
(the job form's text, limits and refusals, a kind without trials, coverage at most 100%, the
outline on a step, Cancel in view, an executed label's worker, the curves in words)."""

from __future__ import annotations

import datetime as dt
import re

import pytest
from playwright.sync_api import Page, expect

from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus, Step, Trial, WorkerRow, utcnow
from flatcell.db.session import Database
from flatcell.policies.shipped import register_shipped
from flatcell.storage import Store
from tests.e2e.browser import chromium, watch_csp
from tests.e2e.test_annotate_page import shown_image, wait_for_new_image
from tests.e2e.test_dashboard_pages import log_in
from tests.e2e.test_label_results import simulated_queue
from tests.helpers import client, fabric_png, running_server

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]

SQUARE = [[[60, 60], [190, 60], [190, 190], [60, 190]]]
COMPLETED = "completed: the cloth's print has the table's own colour"  # a step's outline note


def test_a_suggestion_backspace_the_waiting_result_and_the_outline(
        settings: Settings, db: Database) -> None:
    quiet, key, supervisor = simulated_queue(settings, db, count=2, seed_start=730)
    # No worker from here on: each label's execution stays queued.
    with running_server(quiet) as base, chromium() as browser, \
            client(base, supervisor) as sup:
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        blocked = watch_csp(page)
        page.goto(base)
        page.fill("#key", key)
        page.press("#key", "Enter")
        view, status = page.locator("#view"), page.locator("#status")
        first = shown_image(page)
        expect(view).to_have_attribute("data-suggested", "true", timeout=30_000)
        suggested = (view.get_attribute("data-left"), view.get_attribute("data-right"))
        # The help says what the dashed rings are and what Backspace does with them.
        expect(page.locator(".help")).to_contain_text("suggested pair")
        expect(page.locator(".help")).to_contain_text("a suggestion as it came")

        # The mask outline perception found is drawn over the image, as the API sends it.
        outline = sup.get(f"/api/images/{first}").json()["outline"]
        assert outline and len(outline[0]) >= 3, outline
        svg = page.locator(".view-wrap svg.outline")
        expect(svg).to_be_visible()
        expect(svg).to_have_attribute("data-polygons", str(len(outline)))
        box, canvas = svg.bounding_box(), view.bounding_box()
        assert box and canvas and abs(box["width"] - canvas["width"]) < 1, (box, canvas)
        expect(page.locator("#refusal")).to_be_hidden()  # this picture was not refused
        page.keyboard.press("o")  # the toggle hides it, and brings it back
        expect(svg).to_be_hidden()
        expect(page.locator("#outline-toggle")).not_to_be_checked()
        page.keyboard.press("o")
        expect(svg).to_be_visible()

        # Enter accepts; the result panel waits for the cell and says so, not "executed".
        page.keyboard.press("Enter")
        wait_for_new_image(page, first)
        result = page.locator("#result")
        expect(result).to_be_visible()
        expect(result).to_have_attribute("data-status", "queued", timeout=20_000)
        expect(page.locator("#result-title")).to_have_text(
            "Your last label: waiting for the cell")
        expect(result).not_to_contain_text("executed")

        # The next image comes with its suggestion; one Backspace undoes the label just sent
        # (the suggestion is not taken apart point by point).
        expect(view).to_have_attribute("data-suggested", "true")
        page.keyboard.press("Backspace")
        expect(status).to_contain_text(f"Undone your label of image {first}")
        expect(page.locator("#counts")).to_have_attribute("data-labelled", "0")
        expect(view).to_have_attribute("data-image-id", str(first))
        expect(view).to_have_attribute("data-left", suggested[0] or "")
        expect(view).to_have_attribute("data-right", suggested[1] or "")
        assert blocked == [], blocked


def _stored_trial(db: Database, store: Store, job_id: int) -> tuple[int, int]:
    """A finished trial of one step as a worker would have written it, from a start at
    62.6% to a coverage stored above 1 (as steps were before the core clamped it)."""
    png = fabric_png(11)
    with db.session(write=True) as s:
        trial = Trial(job_id=job_id, index=0, policy="random", policy_version="1", fabric="I",
                      tier="buckles", seed=3, initial_coverage=0.626, final_coverage=1.008,
                      status="done", success=True, operations=1)
        s.add(trial)
        s.flush()
        step = Step(trial_id=trial.id, index=0, status="ok", before_sha=store.put_step_png(png),
                    after_sha=store.put_step_png(fabric_png(12)), coverage_before=0.626,
                    coverage_after=1.008, action_px=[80, 120, 170, 120], reward=1.0,
                    peak_force_n=2.5, travel_m=0.05, stop_reason="force", outline=SQUARE,
                    outline_note=COMPLETED)
        s.add(step)
        s.flush()
        return trial.id, step.id


def _internal_job_on_a_worker(db: Database) -> tuple[int, str]:
    """An executed label running on a worker (rows as the worker writes them; its heartbeat
    ahead of the clock, so the worker stays alive for the whole test)."""
    with db.session(write=True) as s:
        job = Job(kind="execute-label", params={"annotation_id": 1}, status=JobStatus.running,
                  request_hash="0" * 64, priority=100)
        s.add(job)
        s.flush()
        s.add(WorkerRow(id="cell-a", host="cell", pid=1, job_id=job.id,
                        heartbeat_at=utcnow() + dt.timedelta(hours=1),
                        viewer_url="http://127.0.0.1:9"))
        return job.id, "cell-a"


def _select_job(page: Page, job_id: int) -> None:
    page.locator(f'table#jobs tr[data-job-id="{job_id}"] td.kind').click()
    expect(page.locator("section#trial")).to_have_attribute("data-job-id", str(job_id))


def test_the_dashboard_at_1400_px(server: str, keys, db: Database, store: Store,  # type: ignore[no-untyped-def]
                                  settings: Settings) -> None:
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
    with client(server, keys.supervisor) as sup, \
            chromium() as browser:
        done = sup.post("/api/jobs", json={"kind": "flatten", "params": {
            "policy": "random", "trials": 1}}).json()["id"]
        sup.post(f"/api/jobs/{done}/cancel")
        trial_id, _ = _stored_trial(db, store, done)
        generate = sup.post("/api/jobs", json={"kind": "generate", "params": {"count": 1}})
        generate_id = generate.json()["id"]
        sup.post(f"/api/jobs/{generate_id}/cancel")
        internal, worker = _internal_job_on_a_worker(db)
        for _ in range(6):  # long summaries, and more rows than the table shows at once
            sup.post("/api/jobs", json={"kind": "evaluate", "params": {
                "policies": ["random", "wrinkle", "oracle"], "fabrics": ["I", "II", "III", "IV"],
                "seeds": 3}})
        queued = sup.post("/api/jobs", json={"kind": "flatten", "params": {
            "policy": "wrinkle", "trials": 5000}}).json()["id"]  # no worker: stays queued

        blocked: list[str] = []
        page = log_in(browser, server, keys.supervisor, blocked)  # 1400 × 1000
        row = page.locator(f'table#jobs tr[data-job-id="{queued}"]')
        cancel = row.locator("button.cancel")
        expect(cancel).to_be_visible()
        # Cancel is in view, not clipped past the table's right edge (the table's own scroll
        # box, less any scrollbar).
        shown = page.locator("#jobs-panel .jobs-wrap").evaluate("""(w) => {
            const r = w.getBoundingClientRect();
            return [r.left + w.clientLeft, r.left + w.clientLeft + w.clientWidth];
        }""")
        button = cancel.bounding_box()
        assert button is not None
        assert shown[0] <= button["x"] and button["x"] + button["width"] <= shown[1], \
            (button, shown)

        # The viewer names an executed label by what it does, not by a job the table hides.
        assert sup.get("/api/workers").json()["data"][0]["job_internal"] is True
        expect(page.locator(f'table#jobs tr[data-job-id="{internal}"]')).to_have_count(0)
        expect(page.locator("#viewer-status")).to_have_text(
            f"Worker {worker} (executing a demonstrator's label)", timeout=20_000)

        # The job form: the kind's docstring as text with code, the real trials limit, and the
        # refusals marking the field they are about.
        page.click("#new-job-box > summary")
        page.select_option("#new-job-kind", "flatten")
        form = page.locator("#new-job")
        desc = page.locator("#new-job-desc")
        expect(desc.locator("code").first).to_have_text("trials")
        expect(desc).not_to_contain_text("`")
        assert "`" not in form.inner_text()
        trials = form.locator('[data-path="trials"]')
        expect(trials.locator("xpath=..")).to_contain_text("1–5000")
        expect(trials).to_have_attribute("max", "5000")
        form.locator('[data-path="policy"]').select_option("random")
        trials.fill("6000")
        page.click("#new-job-submit")
        error = page.locator("#new-job-error")
        expect(error).to_contain_text("over the limit of 5000 trials per job")
        expect(form.locator('.jf-field.invalid [data-path="trials"]')).to_have_count(1)
        trials.fill("1")
        page.evaluate("""() => {  // a policy the page was offered but the server no longer has
            const s = document.querySelector('[data-path="policy"]');
            s.add(new Option("learned/gone@1", "learned/gone@1"));
            s.value = "learned/gone@1";
        }""")
        page.click("#new-job-submit")
        expect(error).to_contain_text("unknown policy 'learned/gone@1'")
        expect(form.locator('.jf-field.invalid [data-path="policy"]')).to_have_count(1)
        expect(form.locator('.jf-field.invalid [data-path="trials"]')).to_have_count(0)
        page.click("#new-job-box > summary")

        # A kind without trials gets a line, not an empty trials table.
        _select_job(page, generate_id)
        expect(page.locator("section#trial .trials-wrap")).to_be_hidden()
        expect(page.locator("#trial-empty")).to_have_text(
            f"Job {generate_id} (generate) runs no trials: it renders simulated fabrics into "
            "the labelling queue.")

        # A stored trial: coverage at most 100%, the outline over the step's before image.
        _select_job(page, done)
        expect(page.locator("section#trial .trials-wrap")).to_be_visible()
        trial_row = page.locator(f'section#trial tr[data-trial-id="{trial_id}"]')
        expect(trial_row.locator("td.coverage")).to_have_text("62.6% → 100.0%")
        step = page.locator("section#trial div.step").first
        expect(step.locator("dd.coverage")).to_have_text("62.6% → 100.0%")
        expect(page.locator("section#trial .trial-outcome")).to_contain_text("62.6% → 100.0%")
        expect(page.locator("section#trial")).not_to_contain_text("100.8%")
        expect(step.locator('canvas.before[data-loaded="1"]')).to_be_visible(timeout=20_000)
        svg = step.locator(".img-wrap svg.outline")
        expect(svg).to_be_visible()
        expect(svg.locator("path")).to_have_attribute(
            "d", "M60.5 60.5L190.5 60.5L190.5 190.5L60.5 190.5Z")
        page.locator("section#trial input.trial-outline").uncheck()
        expect(svg).to_be_hidden()
        page.locator("section#trial input.trial-outline").check()
        expect(svg).to_be_visible()
        # What perception noted about that outline, beside it, in words.
        expect(step.locator("dd.step-outline-note")).to_have_text(COMPLETED)

        # The curves in words: no build-time names, no raw metric keys as captions.
        page.select_option("#curve-policy", "learned/rl@2")
        summary = page.locator("#curve-summary")
        expect(summary).to_contain_text("trained from")
        expect(summary).not_to_contain_text("trained_parent")
        expect(summary).not_to_contain_text("r1p")
        expect(page.locator("#curve-charts")).to_have_attribute("data-loaded", "1")
        expect(page.locator("#curve-charts figcaption").first).to_have_text(
            re.compile(r"^(Critic|Actor)"))
        assert blocked == [], blocked
