"""Regenerate the README's screenshots of the dashboard's pages on a throwaway database:

    MUJOCO_GL=egl .venv/bin/python docs/screenshots_pages.py

It starts `flatcell up` with one worker, runs a short flatten job with the random policy,
uploads a few images (one of them not an image), has a demonstrator label them, reviews two,
and photographs in headless Chromium: the dashboard with the "New job" form showing a refused
value (docs/new-job.png), the dashboard at 1000×700 (docs/dashboard-narrow.png), the Data page
after the upload (docs/data.png), the Review page (docs/review.png) and the Keys page right
after a key was made (docs/keys.png). About two minutes on two cores."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from docs.screenshots import close_toast, stop_up, submit, wait_job  # noqa: E402
from tests.e2e.browser import chromium  # noqa: E402
from tests.helpers import fabric_png  # noqa: E402

PORT = 8660
BASE = f"http://127.0.0.1:{PORT}"
OUT = ROOT / "docs"


def key(cli: list[str], env: dict[str, str], name: str, role: str) -> str:
    return subprocess.run([*cli, "keys", "create", name, role], env=env, check=True,
                          capture_output=True, text=True).stdout.strip()


def log_in(page, k: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(BASE)
    page.fill("#key", k)
    page.press("#key", "Enter")
    page.locator("header .who").wait_for()


def main() -> None:
    data = Path(tempfile.mkdtemp(prefix="flatcell-pages-"))
    env = {**os.environ, "FLATCELL_DATA_DIR": str(data), "FLATCELL_API_PORT": str(PORT),
           "FLATCELL_VISER_PORT": "8760", "MUJOCO_GL": "egl"}
    cli = [sys.executable, "-m", "cli"]
    subprocess.run([*cli, "db", "upgrade"], env=env, check=True, capture_output=True)
    admin, sup_key = key(cli, env, "ada", "admin"), key(cli, env, "sam", "supervisor")
    demo_keys = [key(cli, env, name, "demonstrator") for name in ("dee", "don")]
    up = subprocess.Popen([*cli, "up", "--workers", "1"], env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL,
                          start_new_session=True)  # its workers in its group
    try:
        with httpx.Client(base_url=BASE, headers={"X-API-Key": sup_key}, timeout=60) as sup:
            for _ in range(120):
                try:
                    if sup.get("/api/health").status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.5)
            flatten = submit(sup, "flatten", policy="random", trials=3, max_ops=3, seed_start=11)
            r = sup.post("/api/images", files=[("files", (f"cam-{i:02d}.png", fabric_png(300 + i),
                                                          "image/png")) for i in range(8)])
            r.raise_for_status()
            for i, k in enumerate(demo_keys):
                with httpx.Client(base_url=BASE, headers={"X-API-Key": k}, timeout=60) as d:
                    for _ in range(3 + i):
                        task = d.post("/api/annotation/next", json={}).json()["task"]
                        cands = task["image"]["candidates"]
                        left = [c for c in cands if c["side"] == "left"][len(cands) // 5]
                        right = [c for c in cands if c["side"] == "right"][-len(cands) // 5]
                        d.post("/api/annotation/submit", json={
                            "lease_token": task["lease_token"], "left_candidate_id": left["id"],
                            "right_candidate_id": right["id"], "lead_time_s": 2.0 + i})
            wait_job(sup, flatten)
            with chromium() as browser:
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                log_in(page, sup_key)
                page.locator(f'table#jobs tr[data-job-id="{flatten}"]').wait_for()
                page.locator("iframe#viewer").wait_for(timeout=60_000)
                page.click("#new-job-box > summary")
                page.select_option("#new-job-kind", "evaluate")
                page.check('input[data-group="policies"][value="random"]')
                page.check('input[data-group="policies"][value="wrinkle"]')
                page.fill('[data-path="seeds"]', "0")
                page.click("#new-job-submit")
                page.locator("#new-job-error").filter(has_text="seeds").wait_for()
                page.wait_for_timeout(3000)  # the viewer's scene
                close_toast(page)
                page.wait_for_timeout(500)
                page.screenshot(path=str(OUT / "new-job.png"))

                narrow = browser.new_page(viewport={"width": 1000, "height": 700})
                log_in(narrow, sup_key)
                narrow.locator('section#trial div.step canvas.after[data-loaded="1"]').first \
                    .wait_for(timeout=60_000)
                narrow.locator("iframe#viewer").scroll_into_view_if_needed()
                narrow.wait_for_timeout(4000)
                close_toast(narrow)
                narrow.wait_for_timeout(500)
                narrow.screenshot(path=str(OUT / "dashboard-narrow.png"), full_page=True)

                page.click("#nav-data")
                page.set_input_files("#files", [
                    {"name": "cam-new.png", "mimeType": "image/png", "buffer": fabric_png(400)},
                    {"name": "cam-03.png", "mimeType": "image/png", "buffer": fabric_png(303)},
                    {"name": "notes.txt", "mimeType": "text/plain", "buffer": b"not an image"}])
                page.locator("#upload-summary").filter(has_text="refused").wait_for()
                page.screenshot(path=str(OUT / "data.png"))

                page.click("#nav-review")
                page.locator("#review-grid canvas[data-loaded='1']").nth(4).wait_for()
                page.keyboard.press("a")
                page.keyboard.press("n")
                page.keyboard.type("left point off the cloth")
                page.keyboard.press("Enter")
                page.keyboard.press("r")
                page.uncheck("#filter-pending")
                page.locator(".review-card[data-review='rejected']").wait_for()
                page.locator(".review-card").nth(2).click()
                page.wait_for_timeout(500)
                page.screenshot(path=str(OUT / "review.png"))

                keys = browser.new_page(viewport={"width": 1400, "height": 800})
                log_in(keys, admin)
                keys.click("#nav-keys")
                keys.fill("#key-name", "lab-scheduler")
                keys.select_option("#key-role", "client")
                keys.click("#key-create")
                keys.locator("#key-once").wait_for()
                keys.screenshot(path=str(OUT / "keys.png"))
    finally:
        stop_up(up)
    print("wrote docs/new-job.png, dashboard-narrow.png, data.png, review.png, keys.png")


if __name__ == "__main__":
    main()
