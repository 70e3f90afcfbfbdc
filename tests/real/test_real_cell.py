"""A whole trial through RealCell: the camera is an OpenCV image-sequence source fed with the
simulated top camera's renders, the arms are the simulated pair behind the DualArm protocol,
and the calibration is the one recovered from a ChArUco board on the simulated table."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from sqlalchemy import select

from flatcell.calibration import Calibration
from flatcell.cell import Action, Snapshots
from flatcell.config import Settings
from flatcell.db.models import Job, Step, Trial
from flatcell.db.session import Database
from flatcell.episode import Episode
from flatcell.jobs.service import create_job
from flatcell.policies import make_policy
from real.camera import OpenCVCamera
from real.cell import RealCell
from real.charuco import calibrate_table
from sim.charuco import DEFAULT_BOARD, render_board
from sim.twin import SimTwin
from tests.helpers import child_env

pytestmark = pytest.mark.heavy

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def board_calibration() -> Calibration:
    """What `flatcell calibrate` finds from a 1024² frame of the board, for the 256² image."""
    view = render_board(size=1024)
    found = calibrate_table(view.image, DEFAULT_BOARD, view.calibration.K, np.zeros(5),
                            board_origin_world=view.origin, table_z=0.0)
    return found.calibration.resized(256, 256)


def test_a_trial_through_the_real_cell_sees_and_moves_the_simulated_twin(
        tmp_path: Path, board_calibration: Calibration) -> None:
    twin = SimTwin(tmp_path)
    twin.start(5003)
    camera = OpenCVCamera(twin.camera_source, size=256)
    cell = RealCell(camera, twin.arms, board_calibration, full_area_px=twin.cell.full_area_px,
                    settle_s=1.0)
    assert not isinstance(cell, Snapshots)  # it claims nothing it cannot do
    try:
        obs = cell.reset(5003)
        assert np.array_equal(obs.image, twin.cell.render())  # the camera sees the cloth now
        episode = Episode(cell, make_policy("wrinkle"), seed=5003, max_ops=3)
        transitions = list(episode.run(obs))
        assert episode.status == "done" and transitions
        for t in transitions:
            assert t.outcome.ok and t.outcome.stop_reason in ("force", "travel")
            assert t.snapshot is None
            # The pads went where the simulator's own camera model puts the chosen pixels.
            truth = twin.cell.calibration.pixel_to_table(
                np.array([t.action.left, t.action.right]))
            assert np.abs(t.outcome.table_points - truth)[:, :2].max() < 1e-3
            assert t.outcome.peak_force_n > 0
        last = transitions[-1]
        assert last.next_observation is not None
        # Closed loop: the image after the last pull is the twin's cloth after it.
        assert np.array_equal(last.next_observation.image, twin.cell.render())
        coverages = [transitions[0].seen.coverage] + [t.next_seen.coverage for t in transitions
                                                       if t.next_seen is not None]
        assert coverages[-1] > coverages[0] + 0.05, coverages
    finally:
        cell.close()
        twin.close()


def test_an_action_off_the_table_is_refused_before_the_arms_move(
        tmp_path: Path, board_calibration: Calibration) -> None:
    twin = SimTwin(tmp_path)
    twin.start(5004)
    cell = RealCell(OpenCVCamera(twin.camera_source), twin.arms, board_calibration,
                    full_area_px=twin.cell.full_area_px)
    try:
        cell.reset(5004)
        before = twin.cell.cloth()
        far = board_calibration.world_to_pixel(np.array([[0.45, 0.3, 0.0]]))[0]
        out = cell.execute(Action(left=tuple(far), right=(156.0, 128.0)))
        # The left pad's point is past the right arm's side: the safety layer refuses it
        # before the driver is asked (the driver's IK would refuse it too: unreachable).
        assert not out.ok and out.stop_reason == "workspace"
        assert "outside its workspace" in (out.error or "")
        assert np.allclose(twin.cell.cloth(), before, atol=1e-4)  # the cloth was not touched
    finally:
        cell.close()
        twin.close()


def test_a_worker_runs_a_flatten_job_on_the_real_cell(tmp_path: Path, settings: Settings,
                                                      db: Database) -> None:
    """The deployment's way: `flatcell calibrate` writes the file, the worker is told
    FLATCELL_CELL=real, its arm driver is the twin's factory and its camera the twin's frames."""
    view = render_board(size=1024)
    board = tmp_path / "board.png"
    cv2.imwrite(str(board), cv2.cvtColor(view.image, cv2.COLOR_RGB2BGR))
    intrinsics = tmp_path / "intrinsics.json"
    intrinsics.write_text(json.dumps({"K": view.calibration.K.tolist(), "dist": [0.0] * 5}))
    cal = tmp_path / "calibration.json"
    proc = subprocess.run(
        [sys.executable, "-m", "cli", "calibrate", "--image", str(board), "--intrinsics",
         str(intrinsics), "--origin", ",".join(map(str, view.origin)), "--table-z", "0",
         "--size", "256", "--out", str(cal)],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    with db.session(write=True) as s:
        job_id = create_job(s, "flatten", {"policy": "wrinkle", "trials": 1, "max_ops": 2},
                            created_by=None)[0].id
    env = child_env(settings.data_dir, MUJOCO_GL="egl", FLATCELL_CELL="real",
                    FLATCELL_REAL_ARMS="sim.twin:arms",
                    FLATCELL_REAL_CAMERA=str(settings.data_dir / "twin" / "frames" / "%06d.png"),
                    FLATCELL_REAL_CALIBRATION=str(cal), FLATCELL_VIEWER_ENABLED="false")
    worker = subprocess.run([sys.executable, "-m", "cli", "worker", "--once"], cwd=ROOT,
                            env=env, capture_output=True, text=True, timeout=200, check=False)
    assert worker.returncode == 0, worker.stderr[-2000:]
    with db.session() as s:
        job = s.get(Job, job_id)
        assert job is not None and job.status.value == "succeeded", job.error
        trial = s.scalar(select(Trial).where(Trial.job_id == job_id))
        assert trial is not None and trial.status == "done" and trial.operations >= 1
        steps = list(s.scalars(select(Step).where(Step.trial_id == trial.id)))
        assert all(st.state is None for st in steps)  # a real cell has no snapshots
        assert all(st.status == "ok" and st.after_sha for st in steps)
