"""A scripted practised labeller in Chromium, with and without the policy's suggestions, and
the executed-label latency while the one worker runs other work.

Setup: a fresh data dir, the shipped learned/il@1, one worker (`flatcell worker`, no viewer)
which renders N simulated starts (a label-oracle job), then executes every submitted label. The
same N images are labelled twice, by two demonstrators (FLATCELL_LABELS_PER_IMAGE=3): without
suggestions (API started without FLATCELL_SUGGESTER) and with them (FLATCELL_SUGGESTER=
learned/il@1); a third labels a few more while the worker runs a long flatten job.

The labeller's own choice on each image is the simulation oracle's label (a label-oracle job
renders the images: the oracle's pair is what a practised demonstrator aims for; the wrinkle
baseline's pair where the oracle's is missing). Per image it looks
for LOOK_S, then without a suggestion clicks the left and the right point (CLICK_S each) and
presses Enter; with one it presses Enter when each suggested point is within 1.5 candidate
spacings of its own, else clicks the point(s) that are not (CLICK_S each) first. The page's own
`lead_time_s` (image drawn → submit) is the seconds per label. Enter → next image drawn is timed
inside the page: a capture-phase keydown listener and a MutationObserver on the canvas's
data-image-id (set by the same synchronous call that draws the image), plus the next animation
frame. The executed-label latency is Enter → the result panel reading "done" (in-page too).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import httpx
import numpy as np
from sqlalchemy import func, select

from bench.server import api_process, last_lines
from flatcell.auth import create_key
from flatcell.config import Settings
from flatcell.db.migrate import upgrade
from flatcell.db.models import (
    Annotation,
    AnnotationSource,
    Image,
    Job,
    JobStatus,
    LabelExecution,
    Side,
    Step,
)
from flatcell.db.session import Database
from flatcell.images import read_png
from flatcell.jobs.service import create_job
from flatcell.perception import PerceptionSettings, perceive
from flatcell.policies.shipped import register_shipped
from flatcell.policies.wrinkle import WrinkleBaseline
from flatcell.storage import Store
from sim import library

SUGGESTER = "learned/il@1"
LOOK_S, CLICK_S = 0.5, 0.35  # a practised person: find the fold, aim and click a point
SEED_START = 640_000  # starts no labelling, training or evaluation job uses
LIBRARY_CACHE = Path(os.environ.get("FLATCELL_BENCH_LIBRARY",
                                    Path.home() / ".cache" / "flatcell" / "bench-sim-library"))

# Timestamps inside the page: each Enter (capture phase, before the page's own handler), each
# new image on the canvas, the next animation frame after it, each result panel status.
PROBE = """
window.__fc = {enter: [], shown: [], frame: [], result: []};
document.addEventListener("keydown", (e) => {
  if (e.key === "Enter") window.__fc.enter.push(performance.now());
}, true);
new MutationObserver((records) => {
  for (const r of records) {
    const el = r.target;
    if (el.id === "view" && r.attributeName === "data-image-id" && el.dataset.imageId) {
      const t = performance.now();
      window.__fc.shown.push([Number(el.dataset.imageId), t]);
      requestAnimationFrame(() => window.__fc.frame.push(performance.now()));
    }
    if (el.id === "result" && r.attributeName === "data-status") {
      window.__fc.result.push([Number(el.dataset.annotationId), el.dataset.status,
                               performance.now()]);
    }
  }
}).observe(document, {subtree: true, attributes: true,
                      attributeFilter: ["data-image-id", "data-status"]});
"""


def _intended(store: Store, settings: Settings, image: Image) -> tuple[int, int]:
    """The labeller's own pair: the wrinkle baseline's points snapped to the image's candidates."""
    seen = perceive(read_png(store.image_path(image.sha256)), full_area_px=image.full_area_px,
                    settings=PerceptionSettings.of(settings))
    action = WrinkleBaseline().act(seen, np.random.default_rng(image.id))
    ids = []
    for side, (x, y) in ((Side.left, action.left), (Side.right, action.right)):
        pool = [c for c in image.candidates if c.side == side]
        ids.append(min(pool, key=lambda c: (c.x - x) ** 2 + (c.y - y) ** 2).id)
    return ids[0], ids[1]


def _worker(data: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "FLATCELL_DATA_DIR": str(data), "FLATCELL_VIEWER_ENABLED": "false",
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("FLATCELL_DATABASE_URL", None)
    log = open(data / "worker.log", "ab")  # noqa: SIM115 - the child keeps its own copy
    return subprocess.Popen([sys.executable, "-m", "cli", "worker", "--lease-s", "10"], env=env,
                            stdout=log, stderr=log)


def _wait(check: Any, timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.2)
    raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")


def _pct(xs: list[float], q: float) -> float | None:
    return round(float(np.percentile(xs, q)), 1) if xs else None


class Labeller:
    """One demonstrator in one Chromium page."""

    def __init__(self, browser: Any, base: str, key: str, cands: dict[int, dict[int, Any]],
                 intended: dict[int, tuple[int, int]], spacing: float) -> None:
        # bypass_csp: the probes run as page scripts (Playwright evaluates them with eval)
        self.page = browser.new_page(viewport={"width": 1280, "height": 900}, bypass_csp=True)
        self.page.add_init_script(PROBE)
        self.cands, self.intended, self.spacing = cands, intended, spacing
        self.page.goto(base)
        self.page.fill("#key", key)
        self.page.press("#key", "Enter")
        self.view = self.page.locator("#view")
        self.accepted = self.points_clicked = 0
        self.shown(None)
        self.page.evaluate("window.__fc.enter = []")  # the login's Enter is no label's

    def shown(self, old: str | None) -> int:
        self.page.wait_for_function(
            "old => { const v = document.querySelector('#view'); "
            "return v && v.dataset.imageId && v.dataset.imageId !== old; }", arg=old or "",
            timeout=60_000)
        return int(self.view.get_attribute("data-image-id") or 0)

    def click(self, cid: int, image_id: int) -> None:
        c = self.cands[image_id][cid]
        box = self.view.bounding_box()
        assert box is not None
        self.page.mouse.click(box["x"] + c.x / 256 * box["width"],
                              box["y"] + c.y / 256 * box["height"])
        self.points_clicked += 1

    def label_one(self, image_id: int) -> None:
        left, right = self.intended[image_id]
        time.sleep(LOOK_S)
        if self.view.get_attribute("data-suggested") == "true":
            sl = int(self.view.get_attribute("data-left") or 0)
            sr = int(self.view.get_attribute("data-right") or 0)
            near = [np.hypot(self.cands[image_id][s].x - self.cands[image_id][w].x,
                             self.cands[image_id][s].y - self.cands[image_id][w].y)
                    <= 1.5 * self.spacing for s, w in ((sl, left), (sr, right))]
            if all(near):
                self.accepted += 1
            for ok, want in zip(near, (left, right), strict=True):
                if not ok:  # a click near a candidate moves the nearer chosen point to it
                    time.sleep(CLICK_S)
                    self.click(want, image_id)
        else:
            for want in (left, right):
                time.sleep(CLICK_S)
                self.click(want, image_id)
        self.page.keyboard.press("Enter")

    def probe(self) -> dict[str, list]:
        return self.page.evaluate("window.__fc")


def _enter_to_shown(fc: dict[str, list]) -> tuple[list[float], list[float]]:
    """ms from each Enter to the next image on the canvas, and to the frame after it."""
    drawn, framed = [], []
    for t in fc["enter"]:
        after = [(i, s) for i, (_, s) in enumerate(fc["shown"]) if s >= t]
        if after:
            i, s = after[0]
            drawn.append(s - t)
            if i < len(fc["frame"]):
                framed.append(fc["frame"][i] - t)
    return drawn, framed


def _phase(browser: Any, base: str, key: str, n: int, cands: dict, intended: dict,
           spacing: float, db: Database, name: str) -> dict[str, Any]:
    lab = Labeller(browser, base, key, cands, intended, spacing)
    image, labelled = None, []
    t0 = time.perf_counter()
    for _ in range(n):
        image = lab.shown(None if image is None else str(image))
        labelled.append(image)
        lab.label_one(image)
    if len(labelled) < len(cands):  # the last Enter's next image, to time it too
        lab.shown(str(image))
    wall = time.perf_counter() - t0
    time.sleep(0.5)
    fc = lab.probe()
    lab.page.close()
    drawn, framed = _enter_to_shown(fc)
    from flatcell.db.models import Annotator

    with db.session() as s:
        rows = list(s.scalars(select(Annotation).join(Annotator, Annotation.annotator_id
                                                      == Annotator.id)
                              .where(Annotator.name == name, Annotation.undone_at.is_(None))))
        lead = [a.lead_time_s for a in rows if a.lead_time_s is not None]
        outcomes = [a.suggestion_outcome for a in rows if a.suggestion_outcome]
    return {"labels": len(rows), "wall_s": round(wall, 1),
            "seconds_per_label_median": round(float(np.median(lead)), 3) if lead else None,
            "seconds_per_label_p95": round(float(np.percentile(lead, 95)), 3) if lead else None,
            "enter_to_next_image_drawn_ms_median": _pct(drawn, 50),
            "enter_to_next_image_drawn_ms_p95": _pct(drawn, 95),
            "enter_to_next_frame_ms_median": _pct(framed, 50),
            "suggestions": {k: outcomes.count(k) for k in ("accepted", "moved", "replaced")},
            "points_clicked": lab.points_clicked}


def _latency_phase(browser: Any, base: str, key: str, n: int, cands: dict, intended: dict,
                   spacing: float, db: Database) -> dict[str, Any]:
    """Labels submitted while the worker runs a flatten job: Enter → result panel 'done'."""
    with db.session(write=True) as s:
        flatten = create_job(s, "flatten", {"policy": "random", "trials": 20, "max_ops": 10,
                                            "seed_start": SEED_START + 5000},
                             created_by=None)[0].id

    def flatten_running() -> bool:
        with db.session() as s:
            return bool(s.scalar(select(Step.id).limit(1)))

    _wait(flatten_running, 300, "the flatten job's first operation")
    lab = Labeller(browser, base, key, cands, intended, spacing)
    image: int | None = None
    for _ in range(n):
        image = lab.shown(None if image is None else str(image))
        lab.label_one(image)
        done_before = len([r for r in lab.probe()["result"] if r[1] == "done"])
        lab.page.wait_for_function(
            f"window.__fc.result.filter(r => r[1] === 'done').length > {done_before}",
            timeout=120_000)
    fc = lab.probe()
    lab.page.close()
    # each Enter → the first 'done' after it (one label in flight at a time)
    lat = []
    dones = [t for _, status, t in fc["result"] if status == "done"]
    for t in fc["enter"]:
        later = [d for d in dones if d >= t]
        if later:
            lat.append((later[0] - t) / 1000)
    with db.session(write=True) as s:
        job = s.get(Job, flatten)
        assert job is not None
        busy = job.status == JobStatus.running
        job.cancel_requested = True
        steps = s.scalar(select(func.count(Step.id)))
    return {"labels": len(lat), "flatten_job_running_throughout": busy,
            "flatten_operations_stored": steps,
            "submit_to_result_on_page_s_median": round(float(np.median(lat)), 2) if lat else None,
            "submit_to_result_on_page_s_p95": round(float(np.percentile(lat, 95)), 2)
            if lat else None, "submit_to_result_on_page_s": [round(x, 2) for x in lat]}


@contextmanager
def chromium() -> Iterator[Any]:
    """Debian's Chromium through Playwright (as tests/e2e/browser.py starts it)."""
    from playwright.sync_api import sync_playwright

    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--no-first-run", "--disable-sync"]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=flags)
        try:
            yield browser
        finally:
            browser.close()


def run(quick: bool = False) -> dict[str, Any]:
    n = 10 if quick else 50
    n_latency = 3 if quick else 10
    with tempfile.TemporaryDirectory(prefix="flatcell-bench-labeller-") as tmp:
        data = Path(tmp)
        settings = Settings(data_dir=data, _env_file=None)
        upgrade(settings.database_url)
        db = Database(settings)
        store = Store(data)
        library.link(store.sim_library, LIBRARY_CACHE)  # settled starts, kept between runs
        with db.session(write=True) as s:
            register_shipped(s, data)
            keys = {name: create_key(s, name, "demonstrator")[1]
                    for name in ("plain", "suggested", "busy")}
            create_job(s, "label-oracle", {"count": n + n_latency, "seed_start": SEED_START},
                       created_by=None)
        worker = _worker(data)
        try:
            t0 = time.perf_counter()

            def generated() -> bool:
                with db.session() as s:
                    return s.scalar(select(Job.status).where(Job.kind == "label-oracle")) \
                        == JobStatus.succeeded
            _wait(generated, 3600, "the label-oracle job")
            generate_s = time.perf_counter() - t0
            with db.session() as s:
                images = list(s.scalars(select(Image).order_by(Image.id)))
                cands = {i.id: {c.id: SimpleNamespace(x=c.x, y=c.y) for c in i.candidates}
                         for i in images}
                oracle = {a.image_id: (a.left_candidate_id, a.right_candidate_id)
                          for a in s.scalars(select(Annotation).where(
                              Annotation.source == AnnotationSource.oracle))}
                intended = {i.id: oracle.get(i.id) or _intended(store, settings, i)
                            for i in images}
                from_oracle = sum(i.id in oracle for i in images)
            env = {"FLATCELL_LABELS_PER_IMAGE": "3"}
            spacing = float(settings.candidate_spacing_px)
            with chromium() as browser:
                with api_process(data, **env) as base:
                    plain = _phase(browser, base, keys["plain"], n, cands, intended, spacing,
                                   db, "plain")
                with api_process(data, **env, FLATCELL_SUGGESTER=SUGGESTER) as base:
                    def warm() -> bool:  # the suggester loads in the background at start
                        r = httpx.post(f"{base}/api/annotation/next", json={"exclude": []},
                                       headers={"X-API-Key": keys["suggested"]}, timeout=60)
                        return bool(r.json()["task"]["suggestion"])
                    _wait(warm, 120, "the suggester")
                    suggested = _phase(browser, base, keys["suggested"], n, cands, intended,
                                       spacing, db, "suggested")

                    def executed() -> bool:
                        with db.session() as s:
                            return not s.scalar(select(LabelExecution.id).where(
                                LabelExecution.status.in_(("queued", "running"))).limit(1))
                    _wait(executed, 900, "the executions of phases 1 and 2")
                    with db.session() as s:
                        rewards = [r for r in s.scalars(select(LabelExecution.reward))
                                   if r is not None]
                    busy = _latency_phase(browser, base, keys["busy"], n_latency, cands,
                                          intended, spacing, db)
            from flatcell.annotation.labellers import figures

            with db.session() as s:
                panel = {r.annotator.name: {
                    "labels": r.labels, "median_lead_time_s": r.median_lead_time_s,
                    "oracle_agreement": r.oracle_agreement,
                    "oracle_distance_px": r.oracle_distance_px, "mean_reward": r.mean_reward,
                    "accepted": r.accepted, "moved": r.moved, "replaced": r.replaced,
                    "mean_moved_px": r.mean_moved_px} for r in figures(s)}
        except Exception as exc:  # noqa: BLE001 - re-raised with the logs
            raise RuntimeError(f"{exc}\nworker: {last_lines(data / 'worker.log')}\n"
                               f"api: {last_lines(data / 'api.log')}") from None
        finally:
            worker.terminate()
            try:
                worker.wait(timeout=20)
            except subprocess.TimeoutExpired:
                worker.kill()
            db.dispose()
            if store.sim_library.is_symlink():
                store.sim_library.unlink()
            shutil.rmtree(data, ignore_errors=True)
    load = os.getloadavg()
    return {"bench": "labeller", "images": n, "suggester": SUGGESTER,
            "labeller_model": {"look_s": LOOK_S, "click_s": CLICK_S,
                               "own_choice": "the oracle's pair",
                               "accepts_within_spacings": 1.5},
            "label_oracle_s": round(generate_s, 1), "own_choice_from_oracle": from_oracle,
            "without_suggestions": plain, "with_suggestions": suggested,
            "executed_mean_reward": round(float(np.mean(rewards)), 3) if rewards else None,
            "executed_labels": len(rewards),
            "executed_latency_with_worker_busy": busy, "labellers_panel": panel,
            "machine_load_avg_1m": round(load[0], 2), "cpus": os.cpu_count()}


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
