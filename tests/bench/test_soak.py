"""`flatcell bench soak --quick`: a short soak with one kill -9 of the API and of the worker
loses no acknowledged label, leaves no job unfinished or failed without a reason, no worker
dead, and answers no 5xx (the 30-minute soak is the same code: docs/robustness.md). 15 s of
the quick run's smaller crowd (bench/soak.py's QUICK_MIX), the kills planned at 5 and 10 s."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.heavy


@pytest.mark.timeout(900)
def test_a_short_soak_with_kills_loses_nothing() -> None:
    env = {**os.environ, "FLATCELL_BENCH_SOAK_S": "15"}
    proc = subprocess.run([sys.executable, "-m", "cli", "bench", "soak", "--json", "--quick"],
                          capture_output=True, text=True, timeout=880, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = json.loads(proc.stdout)["sqlite"]
    assert run["labels_acknowledged"] > 0 and run["labels_lost"] == 0
    assert run["jobs_accepted"] > 0 and run["jobs_unfinished"] == 0
    assert run["jobs_failed_without_reason"] == 0
    assert run["api_kills"] == 1 and run["worker_kills"] == 1
    assert run["worker_restarts"] >= 1 and run["workers_alive"] == 1
    assert run["server_errors"] == 0, run["server_error_samples"]
    assert run["uploads"].get("no_key_64mb 401", 0) > 0  # refused before its body was read
    assert not any(k.startswith("good") and not k.endswith("201") for k in run["uploads"])
    assert run["long_ingest"]["batches"] >= 1 and run["long_ingest"]["failed_batches"] == 0
    assert run["ok"] is True
