"""`flatcell bench annotate --json --quick` runs against a real server and prints one JSON object."""

from __future__ import annotations

import json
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
