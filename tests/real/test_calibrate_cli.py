"""`flatcell calibrate` as a user runs it: a subprocess on a rendered frame of the board."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from flatcell.calibration import Calibration
from sim.charuco import BoardView, render_board
from tests.real.helpers import cloth_corner_errors_m

ROOT = Path(__file__).resolve().parents[2]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cli", "calibrate", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope="module")
def view() -> BoardView:
    return render_board(size=1024)


@pytest.fixture
def files(tmp_path: Path, view: BoardView) -> dict[str, str]:
    image = tmp_path / "board.png"
    cv2.imwrite(str(image), cv2.cvtColor(view.image, cv2.COLOR_RGB2BGR))
    intrinsics = tmp_path / "intrinsics.json"
    intrinsics.write_text(json.dumps({"K": view.calibration.K.tolist(), "dist": [0.0] * 5}))
    return {"image": str(image), "intrinsics": str(intrinsics),
            "origin": ",".join(str(v) for v in view.origin)}


def test_image_to_the_cells_calibration(tmp_path: Path, view: BoardView,
                                        files: dict[str, str]) -> None:
    out = tmp_path / "cal" / "calibration.json"
    proc = run("--image", files["image"], "--intrinsics", files["intrinsics"],
               "--origin", files["origin"], "--squares", "9x7", "--square-mm", "40",
               "--marker-mm", "30", "--dictionary", "DICT_5X5_100",
               "--crop", "128,128,768,768", "--size", "256", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "reprojection error" in proc.stdout and "over 48 ChArUco corners" in proc.stdout
    assert f"wrote {out}" in proc.stdout
    cal = Calibration.load(out)
    assert (cal.width, cal.height) == (256, 256)
    assert cal.metadata["corners"] == 48 and cal.metadata["reprojection_px"] < 0.3
    assert cal.metadata["crop"] == [128, 128, 768, 768]
    true = view.calibration.cropped(128, 128, 768, 768).resized(256, 256)
    assert cloth_corner_errors_m(true, cal).max() < 1e-3


def test_camera_source(tmp_path: Path, view: BoardView, files: dict[str, str]) -> None:
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (1024, 1024))
    writer.write(cv2.cvtColor(view.image, cv2.COLOR_RGB2BGR))
    writer.release()
    out = tmp_path / "calibration.json"
    proc = run("--camera", str(video), "--intrinsics", files["intrinsics"],
               "--origin", files["origin"], "--table-z", "0", "--size", "0", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    cal = Calibration.load(out)
    assert (cal.width, cal.height) == (1024, 1024) and cal.table_z == 0.0
    assert cloth_corner_errors_m(view.calibration, cal).max() < 1e-3


@pytest.mark.parametrize("change,message", [
    ("blank", "no DICT_5X5_100 marker"),
    ("origin", "--origin must be 3 numbers"),
    ("intrinsics", "not an intrinsics file"),
    ("crop", "does not fit"),
])
def test_bad_input_is_exit_2_and_one_line(tmp_path: Path, files: dict[str, str], change: str,
                                          message: str) -> None:
    args = dict(files)
    if change == "blank":
        args["image"] = str(tmp_path / "blank.png")
        cv2.imwrite(args["image"], np.zeros((480, 640, 3), np.uint8))
    elif change == "origin":
        args["origin"] = "0.1,0.2"
    elif change == "intrinsics":
        Path(args["intrinsics"]).write_text('{"camera": 1}')
    extra = ["--crop", "900,0,256,256"] if change == "crop" else []
    proc = run("--image", args["image"], "--intrinsics", args["intrinsics"],
               "--origin", args["origin"], "--out", str(tmp_path / "c.json"), *extra)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (tmp_path / "c.json").exists()
