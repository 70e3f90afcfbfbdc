"""The load test's users (locust, as a library), run in a process of their own by bench/load.py:

    python -m bench.load_users CONFIG.json

locust patches the standard library for gevent when it is imported, so it runs apart from
the bench's own process. Prints one JSON object: every request's time (ms) by kind, failures
and the side figures (events received, job turnaround).

- Demonstrators (FastHttpUser): next → look at the image 0.5–2 s → submit, as a person does.
- Supervisors (HttpUser, requests streams): the dashboard's stream GET /api/events open the
  whole time (reopened every DASHBOARD_STREAM_S, or half the run if shorter), and in a loop:
  GET /api/jobs?limit=50, GET /api/evaluations/table2, the newest job's GET /api/jobs/{id}/events
  read until its `end` or JOB_STREAM_S (a quarter of the run if shorter), a pause.
- REST clients (FastHttpUser): POST /api/jobs (small generate and flatten jobs in turn, with an
  Idempotency-Key), follow the Location every second until it finishes, a pause.
- A probe: GET /api/health twice a second.
Every request counts, from the first user's arrival (all arrive within 4 s, then wait a moment).
One user of each role per key in the config (bench/load.py: 20, 10 and 5; fewer in a quick run).
"""

from __future__ import annotations

# locust must be imported before anything else touches sockets or threads.
import locust  # isort: skip  # noqa: F401

import json
import random
import sys
import time
import uuid
from collections import defaultdict
from pathlib import Path
from typing import Any

import gevent  # type: ignore[import-untyped]
from locust import HttpUser, between, events, task
from locust.clients import HttpSession
from locust.contrib.fasthttp import FastHttpUser
from locust.env import Environment

CONFIG: dict[str, Any] = {}
TIMES: defaultdict[str, list[float]] = defaultdict(list)
FAILURES: defaultdict[str, list[str]] = defaultdict(list)
SIDE: dict[str, Any] = {"events": defaultdict(int),
                        "job_turnaround_s": [], "job_status": defaultdict(int),
                        "next_empty": 0, "submits_acknowledged": 0, "jobs_created": 0}

SPAWN_PER_S = 10  # users arrive over 3.6 s, each then waits a moment before its first request
JOB_STREAM_S = 8.0
DASHBOARD_STREAM_S = 20.0
FOLLOW_LIMIT_S = 120.0


@events.request.add_listener
def _record(request_type: str, name: str, response_time: float, exception: Any = None,
            **_: Any) -> None:
    kind = f"{request_type} {name}"
    if exception is not None:
        FAILURES[kind].append(repr(exception)[:300])
    else:
        TIMES[kind].append(response_time)


class _Keyed:
    """Takes the next API key of its role from the config as each user starts."""

    role = ""

    def _key(self) -> str:
        key: str = CONFIG["keys"][self.role].pop()
        return key


class Demonstrator(_Keyed, FastHttpUser):
    role = "demonstrator"
    fixed_count = 20
    wait_time = between(0, 0)

    def on_start(self) -> None:
        self.headers = {"X-API-Key": self._key()}
        gevent.sleep(random.uniform(0, 2))  # people do not start in the same millisecond

    @task
    def label(self) -> None:
        r = self.client.post("/api/annotation/next", json={"exclude": []}, headers=self.headers)
        if not r.ok:
            return
        t = r.json()["task"]
        if t is None:
            SIDE["next_empty"] += 1
            gevent.sleep(1.0)
            return
        cands = t["image"]["candidates"]
        left = random.choice([c["id"] for c in cands if c["side"] == "left"])
        right = random.choice([c["id"] for c in cands if c["side"] == "right"])
        think = random.uniform(0.5, 2.0)
        gevent.sleep(think)
        r = self.client.post("/api/annotation/submit", headers=self.headers, json={
            "lease_token": t["lease_token"], "left_candidate_id": left,
            "right_candidate_id": right, "lead_time_s": round(think, 3)})
        if r.ok:
            SIDE["submits_acknowledged"] += 1


def read_stream(session: HttpSession, path: str, name: str, headers: dict[str, str],
                limit_s: float) -> bool:
    """Read a server-sent event stream until it ends or limit_s passes. Reported as the GET
    (time to the response's headers) and an SSE request whose time is the time to the first
    event; the events received on the side."""
    t0 = time.perf_counter()
    first: float | None = None
    exc: BaseException | None = None
    ok = True
    try:
        # Reported at once (time to headers); a 4xx/5xx is reported as the GET's failure.
        r = session.get(path, headers=headers, stream=True, timeout=(5, limit_s + 5), name=name)
        try:
            if r.status_code != 200:
                ok = False
            else:
                with gevent.Timeout(max(0.0, limit_s - (time.perf_counter() - t0)), False):
                    tail = b""
                    for chunk in r.iter_content(chunk_size=None):  # as the bytes arrive
                        *lines, tail = (tail + chunk).split(b"\n")
                        for line in lines:
                            if not line.startswith(b"event:"):
                                continue
                            SIDE["events"][name] += 1
                            if first is None:
                                first = time.perf_counter() - t0
                                events.request.fire(request_type="SSE", name=name,
                                                    response_time=first * 1000,
                                                    response_length=0, exception=None)
        finally:
            r.close()  # a stream left half-read: the connection goes, as a closed page's does
    except Exception as e:  # noqa: BLE001 - a broken stream is a failure, reported below
        exc = e
    if exc is not None:
        events.request.fire(request_type="SSE", name=name, response_time=0,
                            response_length=0, exception=exc)
    return ok and exc is None


class Supervisor(_Keyed, HttpUser):
    role = "supervisor"
    fixed_count = 10
    wait_time = between(2, 5)

    def on_start(self) -> None:
        self.headers = {"X-API-Key": self._key(), "Accept": "text/event-stream"}
        self.plain = {"X-API-Key": self.headers["X-API-Key"]}
        dash = HttpSession(self.host, request_event=self.environment.events.request, user=self)
        self.dashboard = gevent.spawn(self._dashboard, dash)
        gevent.sleep(random.uniform(0, 3))

    def on_stop(self) -> None:
        self.dashboard.kill(block=False)

    def _dashboard(self, session: HttpSession) -> None:
        while True:
            # A page left open, reloaded now and then.
            if not read_stream(session, "/api/events", "/api/events", self.headers,
                               min(DASHBOARD_STREAM_S, CONFIG["duration_s"] / 2)):
                gevent.sleep(1.0)  # the page's reconnect delay

    @task
    def watch(self) -> None:
        r = self.client.get("/api/jobs?limit=50", headers=self.plain, name="/api/jobs")
        self.client.get("/api/evaluations/table2", headers=self.plain)
        if not r.ok or not r.json()["data"]:
            return
        newest = r.json()["data"][0]["id"]
        read_stream(self.client, f"/api/jobs/{newest}/events", "/api/jobs/{id}/events",
                    self.headers, min(JOB_STREAM_S, CONFIG["duration_s"] / 4))


class Probe(FastHttpUser):
    """GET /api/health twice a second: what the machine and this harness give an endpoint that
    does nothing, under the same load."""

    fixed_count = 1
    wait_time = between(0.5, 0.5)

    @task
    def health(self) -> None:
        self.client.get("/api/health")


class Client(_Keyed, FastHttpUser):
    role = "client"
    fixed_count = 5
    wait_time = between(1, 3)

    def on_start(self) -> None:
        self.headers = {"X-API-Key": self._key()}
        self.turn = random.randrange(2)
        gevent.sleep(random.uniform(0, 2))

    @task
    def job(self) -> None:
        self.turn += 1
        seed = random.randrange(2**30)
        body = ({"kind": "generate", "params": {"count": 1, "seed_start": seed}}
                if self.turn % 2 else
                {"kind": "flatten", "params": {"policy": "random", "trials": 1, "max_ops": 1,
                                               "seed_start": seed}})
        t0 = time.perf_counter()
        r = self.client.post("/api/jobs", json=body,
                             headers={**self.headers, "Idempotency-Key": uuid.uuid4().hex})
        if r.status_code != 202:
            return
        SIDE["jobs_created"] += 1
        assert r.headers is not None
        location = str(r.headers["Location"])  # 202 + Location, as a scheduler follows it
        while time.perf_counter() - t0 < FOLLOW_LIMIT_S:
            gevent.sleep(1.0)
            r = self.client.get(location, headers=self.headers, name="/api/jobs/{id}")
            if not r.ok:
                return
            status = r.json()["status"]
            if status in ("succeeded", "failed", "cancelled"):
                SIDE["job_status"][status] += 1
                if status == "succeeded":
                    SIDE["job_turnaround_s"].append(time.perf_counter() - t0)
                else:
                    why = RuntimeError(f"job {status}: {(r.text or '')[:300]}")
                    events.request.fire(request_type="JOB", name=body["kind"], response_time=0,
                                        response_length=0, exception=why)
                return


def main(config_path: str) -> None:
    CONFIG.update(json.loads(Path(config_path).read_text()))
    for keyed in (Demonstrator, Supervisor, Client):
        keyed.fixed_count = len(CONFIG["keys"][keyed.role])
    classes: list[type[Any]] = [Demonstrator, Supervisor, Client, Probe]
    env = Environment(user_classes=classes, host=CONFIG["host"], events=events,
                      catch_exceptions=True)
    runner = env.create_local_runner()
    t0 = time.perf_counter()
    runner.start(sum(c.fixed_count for c in classes), spawn_rate=SPAWN_PER_S)
    gevent.spawn_later(CONFIG["duration_s"], runner.quit)
    runner.greenlet.join()
    wall = time.perf_counter() - t0
    exceptions = [{"where": v["traceback"].strip().splitlines()[-1], "count": v["count"]}
                  for v in runner.exceptions.values()]
    side = {k: (dict(v) if isinstance(v, defaultdict) else v) for k, v in SIDE.items()}
    print(json.dumps({"wall_s": wall, "times_ms": TIMES, "failures": FAILURES,
                      "cpu_bound": runner.cpu_warning_emitted,
                      "exceptions": exceptions, **side}))


if __name__ == "__main__":
    main(sys.argv[1])
