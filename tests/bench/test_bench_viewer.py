"""`flatcell bench viewer --json --quick`: frames streamed to one and five viser clients."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.bench.helpers import NO_GL_ENV

pytestmark = pytest.mark.heavy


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
