"""The real cell's code over the wire: the DENSO driver over b-CAP, the ATI sensors over RDT
and the Basler camera through pylon, each talking to its emulator (real/rig.py), the MuJoCo
twin behind them all. A worker runs a whole flatten job with a shipped policy; faults (the rig
gone mid-job, a force over the limit, a person's stop) end as they should."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from flatcell.cell import Action
from flatcell.config import Settings
from flatcell.db.models import Job, JobStatus, Step, Trial
from flatcell.db.session import Database
from flatcell.jobs.service import create_job
from flatcell.perception import perceive
from real.cell import RealCell, real_cell
from real.rig import Rig, rig_process as start_rig, rig_settings
from sim.kinematics import DualArmKinematics
from tests.helpers import PATIENCE_S, child_env, shared_sim_library

pytestmark = [pytest.mark.heavy, pytest.mark.timeout(600)]
ROOT = Path(__file__).resolve().parents[2]


def rig_env(info: dict, data_dir: Path, **more: str) -> dict[str, str]:
    return child_env(data_dir, **rig_settings(info), FLATCELL_VIEWER_ENABLED="false", **more)


@pytest.fixture
def rig_process(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[bytes], dict]]:
    """`python -m real.rig` as its own process, as a lab would start its test rig."""
    with start_rig(tmp_path / "rig", library=shared_sim_library(),
                   start_timeout_s=PATIENCE_S) as (proc, info):
        yield proc, info


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    """This module's in-process rig (tests/real/conftest.py's, shared by its tests), seed 5001
    laid; with the run's state library, so each lay of a start settled before is loaded."""
    folder = tmp_path_factory.mktemp("rig")
    r = Rig(folder / "rig", library=shared_sim_library())
    r.start(5001)
    yield r
    r.close()


@pytest.mark.shipped  # learned/rl@2
def test_a_worker_runs_a_flatten_job_over_the_wire(
        rig_process: tuple[subprocess.Popen[bytes], dict], settings: Settings,
        db: Database) -> None:
    _, info = rig_process
    with db.session(write=True) as s:
        job_id = create_job(s, "flatten", {"policy": "learned/rl@2", "trials": 2, "max_ops": 3,
                                           "seed_start": 5000}, created_by=None)[0].id
    worker = subprocess.run([sys.executable, "-m", "cli", "worker", "--once"], cwd=ROOT,
                            env=rig_env(info, settings.data_dir), capture_output=True,
                            text=True, timeout=500, check=False)
    assert worker.returncode == 0, worker.stderr[-3000:]
    with db.session() as s:
        job = s.get(Job, job_id)
        assert job is not None and job.status == JobStatus.succeeded, job.error
        trials = list(s.scalars(select(Trial).where(Trial.job_id == job_id)
                                .order_by(Trial.index)))
        steps = list(s.scalars(select(Step).join(Trial).where(Trial.job_id == job_id)))
    assert [t.seed for t in trials] == [5000, 5001]  # the operator laid each trial's cloth
    assert all(t.status == "done" and t.operations >= 1 for t in trials)
    assert all(st.status == "ok" and st.stop_reason in ("force", "travel") for st in steps)
    # The wrists' sensors were read over RDT: the pulls felt the cloth.
    assert max(st.peak_force_n or 0.0 for st in steps) > 1.0
    assert all(st.coverage_after is not None for st in steps)


def test_the_rig_gone_mid_job_fails_the_job_in_words(
        rig_process: tuple[subprocess.Popen[bytes], dict], settings: Settings,
        db: Database, tmp_path: Path) -> None:
    proc, info = rig_process
    with db.session(write=True) as s:
        job_id = create_job(s, "flatten", {"policy": "random", "trials": 5, "max_ops": 3,
                                           "seed_start": 5000}, created_by=None)[0].id
    log = (tmp_path / "worker.log").open("wb")
    worker = subprocess.Popen([sys.executable, "-m", "cli", "worker"], cwd=ROOT,
                              env=rig_env(info, settings.data_dir), stdout=log, stderr=log)
    try:
        deadline = time.monotonic() + PATIENCE_S
        while True:
            with db.session() as s:
                if s.scalar(select(Step.id).join(Trial).where(Trial.job_id == job_id)):
                    break
            assert time.monotonic() < deadline, (tmp_path / "worker.log").read_text()[-3000:]
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)  # every device at once: the cable pulled
        while True:
            with db.session() as s:
                job = s.get(Job, job_id)
                assert job is not None
                if job.status.finished:
                    break
            assert time.monotonic() < deadline + PATIENCE_S, "the job did not end"
            time.sleep(0.2)
        assert job.status == JobStatus.failed
        error = job.error or ""
        assert "Traceback" not in error and error, error
        assert worker.poll() is None  # the worker lives on
    finally:
        worker.terminate()
        worker.wait(timeout=60)
        log.close()


def on_the_rig(rig: Rig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
               **settings: str) -> RealCell:
    """The real cell as a worker builds it from its environment, on the in-process rig."""
    for key, value in {**rig_settings(rig.describe()), **settings}.items():
        monkeypatch.setenv(key, value)
    return real_cell(Settings(data_dir=tmp_path, _env_file=None))  # type: ignore[call-arg]


def middle(cell: RealCell) -> Action:
    seen = perceive(cell.observe().image, full_area_px=cell.full_area_px)
    c = seen.candidates
    return Action(left=tuple(map(float, c.left[len(c.left) // 2])),
                  right=tuple(map(float, c.right[len(c.right) // 2])))


def test_a_press_over_the_force_limit_is_aborted_over_the_wire(
        rig: Rig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The press goes to 3 N.
    cell = on_the_rig(rig, tmp_path, monkeypatch, FLATCELL_SAFETY_MAX_FORCE_N="2.6")
    try:
        cell.reset(5001)
        out = cell.execute(middle(cell))
        assert not out.ok and out.stop_reason == "force_limit"
        assert "over the 2.6 N limit" in (out.error or "")
        home = {s: cell.arms.inner.home[s] for s in ("left", "right")}  # type: ignore[attr-defined]
        assert all(np.allclose(rig.twin.joints(s), home[s], atol=1e-6) for s in home)
    finally:
        cell.close()


def test_a_stop_halts_a_running_pull_within_one_period(
        rig: Rig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cell = on_the_rig(rig, tmp_path, monkeypatch)
    try:
        cell.reset(5001)
        action = middle(cell)
        stopped: dict[str, object] = {}

        def stop_when_pulling() -> None:
            # In the pull, not the press: the pads hold the cloth and have moved 2 mm apart
            # (the pull moves a pad up to 0.8 mm a period; the press moves down, 2 mm a
            # period, and a stop there may let one such period through).
            kin = DualArmKinematics()  # this thread's own: Pinocchio's data is not shared

            def apart() -> float:
                left, right = (kin.tcp_pose(s, rig.twin.joints(s)).translation
                               for s in ("left", "right"))
                return float(np.linalg.norm((left - right)[:2]))

            deadline = time.monotonic() + PATIENCE_S
            while not any(rig.twin._gripped.values()):
                if time.monotonic() > deadline:
                    return
                time.sleep(0.002)
            start = apart()
            while apart() < start + 0.002:
                if time.monotonic() > deadline:
                    return
                time.sleep(0.002)
            stopped["periods"] = rig.twin.periods
            cell.stop("stopped by sam: test")
            stopped["q"] = {s: rig.twin.joints(s) for s in ("left", "right")}

        watcher = threading.Thread(target=stop_when_pulling)
        watcher.start()
        out = cell.execute(action)
        watcher.join()
        assert not out.ok and out.stop_reason == "stopped", out
        time.sleep(0.3)  # the driver streams on: the arms hold where they were
        q_then = stopped["q"]
        assert isinstance(q_then, dict)
        # At most the one period already on the wire, in pad travel: the pull moves a pad at
        # most 0.8 mm a period (0.1 m/s for 8 ms). Joint angles are no measure of it: the same
        # 0.8 mm is 1e-3 rad at one joint and 4e-3 at another, and under load the stop can
        # return before the period on the wire is answered.
        kin = DualArmKinematics()  # our own: the twin's Pinocchio data is its thread's
        moved_mm = max(1e3 * float(np.linalg.norm(
            kin.tcp_pose(s, rig.twin.joints(s)).translation
            - kin.tcp_pose(s, q_then[s]).translation)) for s in q_then)
        assert moved_mm < 1.2, f"a pad moved {moved_mm:.2f} mm after the stop returned"
        with pytest.raises(Exception, match="stopped"):
            cell.arms.travel({"left": np.array([-0.2, 0.0, 0.05])})
        cell.reset(5001)  # a new trial lifts the stop
        assert cell.execute(middle(cell)).ok
    finally:
        cell.close()
