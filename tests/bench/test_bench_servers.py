"""The servers' benches (`flatcell bench annotate|load --json --quick`): the real API, real
labellers and clients; they print one JSON object and lose nothing. A file of their own: the
bench tests run in parallel (make test distributes files)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.bench.helpers import bench_json

pytestmark = pytest.mark.heavy


def test_annotate_bench_prints_figures_and_loses_nothing() -> None:
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", "annotate", "--json",
                           "--quick"], capture_output=True, text=True, timeout=800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout)
    assert figures["labellers"] == 10 and figures["rounds"] == 2  # --quick
    per_phase = 10 * 2  # each labeller labels once a round
    assert figures["acknowledged"] == figures["stored"] == per_phase * 2  # two phases
    assert figures["lost"] == 0 and figures["doubled"] == 0
    for phase in ("closed_loop", "paced"):
        assert figures[phase]["labels"] == per_phase
        assert 0 < figures[phase]["p50_ms"] <= figures[phase]["p95_ms"]
        assert figures[phase]["api_cpu_ms_per_label"] > 0  # the server's own time, per label


LOAD_KINDS = {
    "POST /api/annotation/next", "POST /api/annotation/submit",  # demonstrators
    # supervisors: the dashboard's stream (time to headers, to the first event) and the rest
    "GET /api/events", "SSE /api/events",
    "GET /api/jobs", "GET /api/evaluations/table2",
    "GET /api/jobs/{id}/events", "SSE /api/jobs/{id}/events",
    "POST /api/jobs", "GET /api/jobs/{id}",  # REST clients
    "GET /api/health",  # the probe
}


def test_load_bench_mixes_every_user_kind_without_an_error() -> None:
    """10 s of the mix on SQLite (--quick: a smaller crowd, every kind of user in it), a worker
    running the client's jobs."""
    figures = bench_json("load")
    assert set(figures) >= {"sqlite"} and "postgresql" not in figures  # --quick: SQLite only
    run = figures["sqlite"]
    assert figures["errors"] == run["errors"] == 0, run["error_samples"] or run["exceptions"]
    assert set(run["kinds"]) == LOAD_KINDS
    for kind, row in run["kinds"].items():
        assert row["errors"] == 0 and row["requests"] > 0, kind
        assert 0 < row["p50_ms"] <= row["p95_ms"] <= row["max_ms"], kind
    assert run["labels_acknowledged"] > 0 and run["labels_lost"] == 0
    assert run["labels_stored"] >= run["labels_acknowledged"]
    # One worker on a busy machine may finish none of them in 10 s: none may fail or be lost.
    assert run["jobs"]["created"] >= 1 and run["jobs"].get("failed", 0) == 0, run["jobs"]
    assert run["jobs"]["failed_in_database"] == 0 and run["jobs_lost"] == 0
    assert run["sse_events_received"]["/api/events"] > 0
