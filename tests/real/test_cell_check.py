"""`flatcell cell check` on the test rig (every device answers) and on nothing (each device's
reason, exit 1)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.server import free_port
from real.rig import Rig, rig_settings
from tests.helpers import child_env

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parents[2]


def check(env: dict[str, str], tmp_path: Path) -> subprocess.CompletedProcess[str]:
    full = child_env(tmp_path, **env)
    return subprocess.run([sys.executable, "-m", "cli", "cell", "check", "--servo-s", "1",
                           "--ft-samples", "100", "--json"], cwd=ROOT, env=full,
                          capture_output=True, text=True, timeout=240, check=False)


def test_every_device_of_the_rig_answers(rig: Rig, tmp_path: Path) -> None:
    proc = check(rig_settings(rig.describe()), tmp_path)
    report = json.loads(proc.stdout)
    devices = {d["device"]: d for d in report["devices"]}
    assert set(devices) == {"left arm", "right arm", "left F/T", "right F/T", "camera",
                            "calibration"}
    for side in ("left", "right"):
        arm = devices[f"{side} arm"]
        # Lock-step with the twin: as many periods as it steps in a second.
        assert arm["facts"]["servo"]["sent"] > 10 and arm["facts"]["round_trip_p50_ms"] > 0
        assert len(arm["facts"]["joints_deg"]) == 6
        ft = devices[f"{side} F/T"]
        assert ft["ok"], ft["problems"]
        assert ft["facts"]["lost"] == 0 and ft["facts"]["rate_hz"] > 0
    camera = devices["camera"]
    assert camera["ok"] and camera["facts"]["model"] == "Emulation" and camera["facts"]["fps"] > 2
    assert devices["calibration"]["ok"]
    # The servo timing is this machine's: ok, or a failure that says why.
    assert proc.returncode == (0 if report["ok"] else 1)
    for side in ("left", "right"):
        arm = devices[f"{side} arm"]
        assert arm["ok"] or all("servo" in p for p in arm["problems"]), arm["problems"]


def test_a_cell_with_nothing_there_says_what_is_missing(tmp_path: Path) -> None:
    dead = str(free_port())
    proc = check({"FLATCELL_CELL": "real", "FLATCELL_REAL_ARMS": "real.denso:arms",
                  "FLATCELL_DENSO_LEFT_PORT": dead, "FLATCELL_DENSO_RIGHT_PORT": dead,
                  "FLATCELL_DENSO_TIMEOUT_S": "1", "FLATCELL_REAL_CAMERA": "basler:0",
                  "PYLON_CAMEMU": "0"}, tmp_path)
    assert proc.returncode == 1, proc.stderr[-2000:]
    devices = {d["device"]: d for d in json.loads(proc.stdout)["devices"]}
    left = devices["left arm"]
    assert not left["ok"] and f"127.0.0.1:{dead}" in " ".join(left["problems"])
    assert devices["left F/T"]["problems"] == ["no force sensor: set FLATCELL_ATI_LEFT"]
    assert not devices["camera"]["ok"]
    assert devices["calibration"]["problems"][0].startswith("no calibration")


def test_the_simulated_cell_has_nothing_to_check(tmp_path: Path) -> None:
    full = {**os.environ, "FLATCELL_DATA_DIR": str(tmp_path), "FLATCELL_CELL": "sim"}
    proc = subprocess.run([sys.executable, "-m", "cli", "cell", "check"], cwd=ROOT, env=full,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0 and "simulated cell has no devices" in proc.stdout
