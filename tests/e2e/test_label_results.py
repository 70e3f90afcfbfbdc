"""In Chromium: a demonstrator accepts the policy's suggestion with Enter, and the executed
result of that label (before → after, coverage, reward) appears beside the next image."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from sqlalchemy import select

from backend.main import FRONTEND_DIST
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.models import Annotation, LabelExecution
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from flatcell.policies.shipped import register_shipped
from tests.e2e.browser import chromium, watch_csp
from tests.e2e.test_annotate_page import shown_image, wait_for_new_image
from tests.helpers import running_server
from tests.worker.helpers import start_worker, stop
from worker.runner import Worker

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]


def simulated_queue(settings: Settings, db: Database, *, count: int,
                    seed_start: int) -> tuple[Settings, str, str]:
    """The shipped policies, a demonstrator's and a supervisor's key, and ``count`` simulated
    images (with their starts) in the queue: the settings to serve them with (no viewer,
    learned/il@1 suggesting) and the two keys."""
    assert (FRONTEND_DIST / "index.html").exists(), "build the frontend first: make build"
    quiet = settings.model_copy(update={"viewer_enabled": False, "suggester": "learned/il@1"})
    with db.session(write=True) as s:
        register_shipped(s, settings.data_dir)
        key = create_key(s, "dee", "demonstrator")[1]
        supervisor = create_key(s, "sam", "supervisor")[1]
        create_job(s, "generate", {"count": count, "seed_start": seed_start}, created_by=None)
    Worker(quiet, lease_s=5).run(exit_when_idle=True)
    return quiet, key, supervisor


def test_accept_a_suggestion_with_enter_and_see_the_label_executed(
        settings: Settings, db: Database, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    quiet, key, supervisor = simulated_queue(settings, db, count=3, seed_start=720)
    monkeypatch.setenv("FLATCELL_VIEWER_ENABLED", "false")
    worker = start_worker(settings, lease_s=5, log=tmp_path / "worker.log")
    try:
        with running_server(quiet) as base, chromium() as browser:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            blocked = watch_csp(page)
            page.goto(base)
            page.fill("#key", key)
            page.press("#key", "Enter")
            view = page.locator("#view")
            first = shown_image(page)
            expect(view).to_have_attribute("data-suggested", "true")
            expect(view).to_have_attribute("data-left", re.compile(r"^\d+$"))
            expect(page.locator("#status")).to_contain_text("Enter accepts")
            suggested = (int(view.get_attribute("data-left") or 0),
                         int(view.get_attribute("data-right") or 0))
            page.keyboard.press("Enter")
            wait_for_new_image(page, first)
            result = page.locator("#result")
            expect(result).to_be_visible()
            expect(result).to_have_attribute("data-status", "done", timeout=90_000)
            expect(page.locator("#result-line")).to_contain_text(
                re.compile(r"image \d+: coverage \d+% → \d+% · reward [+-]\d\.\d\d"))
            expect(page.locator("#result-after")).to_have_attribute("src", re.compile("^blob:"))
            page.screenshot(path=str(tmp_path / "executed.png"))
            assert blocked == [], blocked

            # the supervisor's labellers panel: dee's label, the suggestion accepted, a reward
            board = browser.new_page(viewport={"width": 1400, "height": 1000})
            board_blocked = watch_csp(board)
            board.goto(base)
            board.fill("#key", supervisor)
            board.press("#key", "Enter")
            row = board.locator('#labellers tr[data-annotator="dee"]')
            expect(row).to_contain_text("accepted 100%", timeout=20_000)
            expect(row.locator("td").nth(5)).not_to_have_text("–")  # the mean reward
            board.locator("#labellers").screenshot(path=str(tmp_path / "labellers.png"))
            assert board_blocked == [], board_blocked
    finally:
        stop(worker)
    with db.session() as s:
        a = s.scalars(select(Annotation).where(Annotation.image_id == first)).one()
        assert (a.left_candidate_id, a.right_candidate_id) == suggested
        assert (a.suggested_by, a.suggestion_outcome) == ("learned/il@1", "accepted")
        e = s.scalars(select(LabelExecution).where(LabelExecution.annotation_id == a.id)).one()
        assert e.status == "done" and e.reward is not None
