"""`flatcell sim demo` and the simulator benchmarks, run as a user runs them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

pytestmark = pytest.mark.heavy

ENV = {**os.environ, "MUJOCO_GL": "egl"}


def flatcell(*args: str, timeout: int = 800) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cli", *args], env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def test_demo_writes_before_and_after_with_the_points(tmp_path: Path) -> None:
    proc = flatcell("sim", "demo", "--seed", "3", "--out", str(tmp_path), "--overview")
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert report["coverage_after"] > report["coverage_before"]
    before, after = report["coverage_before"], report["coverage_after"]
    expected = (after - before) / (1 - before)
    assert report["reward"] == pytest.approx(expected, abs=1e-3)  # from rounded coverages
    before = cv2.imread(report["images"][0])
    lx, ly = (int(v) for v in report["left_px"])
    assert tuple(before[ly, lx]) == (0, 200, 0)  # BGR of the paper's left green
    assert cv2.imread(str(tmp_path / "seed3-I-buckles-oracle-cell.png")).shape == (480, 640, 3)


def test_demo_refuses_unknown_fabric_and_policy(tmp_path: Path) -> None:
    proc = flatcell("sim", "demo", "--fabric", "V", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown fabric type 'V'" in proc.stderr
    proc = flatcell("sim", "demo", "--policy", "best", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown policy" in proc.stderr


def test_task_bench_reports_the_regime() -> None:
    """--quick: one seed of the default start (the other starts' pieces, flat areas and
    coverage windows are tests/sim/test_shapes.py's)."""
    proc = flatcell("bench", "task", "--json", "--quick")
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout)
    [t] = figures["starts"]
    assert (t["tier"], t["shape"], t["seeds"]) == ("buckles", "square", 1)
    assert 0.6 <= t["initial_coverage"]["median"] <= 0.92
    assert 0.0 <= t["random_one_op_success"] <= 1.0
    assert 0.0 <= t["oracle_one_op_success"] <= 1.0
    assert 0.3 < t["oracle_median_coverage_after"] <= 1.05
    assert t["full_area_px"] > 0 and t["oracle_label_s"]["mean"] > 0
