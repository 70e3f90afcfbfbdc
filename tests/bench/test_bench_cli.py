"""`flatcell bench annotate --json --quick` runs against a real server and prints one JSON object."""

from __future__ import annotations

import json
import os
import subprocess
import sys


def test_annotate_bench_prints_figures_and_loses_nothing() -> None:
    proc = subprocess.run([sys.executable, "-m", "flatcell.cli", "bench", "annotate", "--json",
                           "--quick"], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout)
    assert figures["acknowledged"] == figures["stored"] == 20 * 3 * 2  # labellers×rounds×phases
    assert figures["lost"] == 0 and figures["doubled"] == 0
    for phase in ("closed_loop", "paced"):
        assert figures[phase]["labels"] == 60
        assert 0 < figures[phase]["p50_ms"] <= figures[phase]["p95_ms"]


def test_viewer_bench_counts_frames_for_one_and_five_clients() -> None:
    proc = subprocess.run([sys.executable, "-m", "flatcell.cli", "bench", "viewer", "--json",
                           "--quick"], capture_output=True, text=True, timeout=240,
                          env={**os.environ, "MUJOCO_GL": "egl"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    figures = json.loads(proc.stdout)  # viser's banner went to stderr: stdout is one object
    assert set(figures["clients"]) == {"0", "1", "5"}
    for n in ("1", "5"):
        row = figures["clients"][n]
        assert row["cloth_frames_per_s"] > 5 and row["kb_per_s"] > 10
        assert row["operation_s_off"] > 0 and row["operation_s_on"] > 0
    assert "cloth_frames_per_s" not in figures["clients"]["0"]
    assert figures["overhead_pct_max"] == max(r["overhead_pct"]
                                              for r in figures["clients"].values())
