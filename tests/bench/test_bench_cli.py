"""`flatcell bench NAME --json --quick` runs the real parts and prints one JSON object."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import torch

from flatcell.policies.shipped import SHIPPED

# As a user runs them outside `make` (which exports MUJOCO_GL): the simulator's benches pick
# a headless backend themselves (sim/__init__.py).
NO_GL_ENV = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}


def test_annotate_bench_prints_figures_and_loses_nothing() -> None:
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", "annotate", "--json",
                           "--quick"], capture_output=True, text=True, timeout=800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout)
    assert figures["acknowledged"] == figures["stored"] == 20 * 3 * 2  # labellers×rounds×phases
    assert figures["lost"] == 0 and figures["doubled"] == 0
    for phase in ("closed_loop", "paced"):
        assert figures[phase]["labels"] == 60
        assert 0 < figures[phase]["p50_ms"] <= figures[phase]["p95_ms"]
        assert figures[phase]["api_cpu_ms_per_label"] > 0  # the server's own time, per label


def test_viewer_bench_counts_frames_for_one_and_five_clients() -> None:
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", "viewer", "--json",
                           "--quick"], capture_output=True, text=True, timeout=800,
                          env=NO_GL_ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout)  # viser's banner went to stderr: stdout is one object
    assert set(figures["clients"]) == {"0", "1", "5"}
    for n in ("1", "5"):
        row = figures["clients"][n]
        assert row["cloth_frames_per_s"] > 0 and row["kb_per_s"] > 0  # a rate: no floor
        assert row["operation_s_off"] > 0 and row["operation_s_on"] > 0
    assert "cloth_frames_per_s" not in figures["clients"]["0"]
    assert figures["overhead_pct_max"] == max(r["overhead_pct"]
                                              for r in figures["clients"].values())


def bench_json(name: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", name, "--json",
                           "--quick"], capture_output=True, text=True, timeout=800,
                          env=NO_GL_ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def test_policy_bench_times_the_shipped_decision_beside_the_paper_network() -> None:
    figures = bench_json("policy")
    shipped = figures["shipped"]
    assert figures["shipped_decision_median_ms"] == shipped["whole"]["median_ms"] > 0
    # The first shipped policy, as its file describes it (whatever the release ships).
    first = SHIPPED[0]
    config = torch.load(first.path, map_location="cpu", weights_only=True)["config"]
    assert shipped["policy"] == first.policy_name
    assert shipped["crop_side"] == config["crop_side"]
    assert shipped["perception"]["median_ms"] < shipped["whole"]["p90_ms"]
    assert figures["paper_256"]["attention"]["median_ms"] > 0
    assert figures["networks_by_size"]["64"]["pn_samples_per_s"] > 0


def test_imitation_bench_breaks_the_gap_down_per_decision() -> None:
    figures = bench_json("imitation")
    assert figures["trials"] == 1 and 0 <= figures["label_executed"]["one_op_success"] <= 1
    # --quick: the first and the last shipped policy.
    assert set(figures["checkpoints"]) == {SHIPPED[0].policy_name, SHIPPED[-1].policy_name}
    for item in (SHIPPED[0], SHIPPED[-1]):
        variants = figures["checkpoints"][item.policy_name]
        assert {"an_raw", "an_snapped", "pn_alone"} <= set(variants)
        for row in variants.values():
            assert 0 <= row["one_op_success"] <= 1 and row["point_error_px_median"] >= 0
        # A checkpoint with a critic (an RL round) has its decision too; one without has none.
        has_critic = "critic" in torch.load(item.path, map_location="cpu", weights_only=True)
        assert ("critic_k8" in variants) == has_critic, item.policy_name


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
    """10 s of the mix on SQLite, a worker running the clients' jobs."""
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
