"""The contract every registered cell keeps (worker/cells.py), and each capability it claims.

The real cell runs on its simulated twin (sim/twin.py): OpenCV reads the twin's camera frames,
the twin's arms sit behind the DualArm protocol, and the calibration is the one `flatcell
calibrate` recovers from a ChArUco board on the simulated table.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flatcell.calibration import Calibration
from flatcell.cell import (
    Action,
    Cell,
    FaultDrills,
    FrameSource,
    OracleAccess,
    Records,
    Snapshots,
)
from flatcell.config import Settings
from flatcell.episode import Episode, Seeing
from flatcell.policies import make_policy
from real.charuco import calibrate_table
from sim.charuco import DEFAULT_BOARD, render_board
from tests.helpers import share_sim_library
from worker.cells import CELLS, make_cell

pytestmark = pytest.mark.heavy

SEED = 5002


@pytest.fixture(scope="module")
def calibration_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    view = render_board(size=1024)
    found = calibrate_table(view.image, DEFAULT_BOARD, view.calibration.K, np.zeros(5),
                            board_origin_world=view.origin, table_z=0.0)
    path = tmp_path_factory.mktemp("cal") / "calibration.json"
    found.calibration.resized(256, 256).save(path)
    return path


@pytest.fixture(scope="module", params=sorted(CELLS))
def cell(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
         calibration_file: Path) -> Iterator[Cell]:
    """One cell of each kind for the module (each test starts from a reset): making one costs
    seconds (the sim measures its flat area; the twin renders its first frames)."""
    tmp_path = tmp_path_factory.mktemp(request.param)
    settings = Settings(data_dir=tmp_path, cell=request.param, real_arms="sim.twin:arms",
                        real_camera=str(tmp_path / "twin" / "frames" / "%06d.png"),
                        real_calibration=calibration_file, full_area_px=16300)
    share_sim_library(tmp_path)
    made = make_cell(settings)
    yield made
    made.close()


def centre_pull(cell: Cell, image: np.ndarray) -> Action:
    """Two candidates on the centroid's row, 5 cm either side of the cloth's middle."""
    seen = Seeing()(cell.observe())
    cands = seen.candidates
    mid = np.concatenate([cands.left, cands.right]).mean(axis=0)
    left = cands.left[np.argmin(np.linalg.norm(cands.left - (mid - [25, 0]), axis=1))]
    right = cands.right[np.argmin(np.linalg.norm(cands.right - (mid + [25, 0]), axis=1))]
    return Action(left=tuple(map(float, left)), right=tuple(map(float, right)))


def test_a_reset_is_an_observation_of_cloth_on_the_table(cell: Cell) -> None:
    obs = cell.reset(SEED)
    cal = obs.calibration
    assert isinstance(cal, Calibration) and cal is cell.calibration
    assert obs.image.dtype == np.uint8 and obs.image.shape == (cal.height, cal.width, 3)
    assert obs.full_area_px == cell.full_area_px > 0
    seen = Seeing()(obs)
    assert 0.5 <= seen.coverage <= 1.0  # a crumpled cloth, seen whole
    assert len(seen.candidates.left) and len(seen.candidates.right)
    # The image centre is on the table near the cloth's middle, under the camera.
    centre = cal.pixel_to_table(np.array([[cal.width / 2, cal.height / 2]]))[0]
    assert abs(centre[2] - cal.table_z) < 1e-9 and np.hypot(*centre[:2]) < 0.05
    assert np.array_equal(cell.observe().image, obs.image)  # nothing moved, nothing changed


def test_an_operation_is_carried_out_where_the_pixels_are(cell: Cell) -> None:
    obs = cell.reset(SEED)
    action = centre_pull(cell, obs.image).located(obs.calibration)
    out = cell.execute(action)
    assert out.ok and out.error is None and out.stop_reason in ("force", "travel")
    assert out.table_points is not None
    assert np.allclose(out.table_points, action.table_m)  # one conversion, shared
    assert 0 < out.travel_m <= 0.1 and out.peak_force_n > 0
    assert {"approach", "press", "pull"} <= set(out.timings_s)
    assert len(out.force_trace) and np.all(np.diff(out.force_trace[:, 0]) > 0)
    after = cell.observe()
    assert not np.array_equal(after.image, obs.image)  # the cloth moved


def test_a_point_the_arms_cannot_reach_is_refused_and_the_cell_goes_on(cell: Cell) -> None:
    obs = cell.reset(SEED)
    far = obs.calibration.world_to_pixel(np.array([[0.45, 0.3, 0.0]]))[0]
    out = cell.execute(Action(left=tuple(far), right=(156.0, 128.0)))
    # Past the right arm's side: every cell's safety layer refuses it (workspace) before the
    # arms' IK would (unreachable), and nothing has moved.
    assert not out.ok and out.stop_reason in ("workspace", "unreachable")
    assert "outside its workspace" in (out.error or "") or "reach" in (out.error or "")
    assert np.array_equal(cell.observe().image, obs.image)
    assert cell.execute(centre_pull(cell, obs.image)).ok  # and the next one works


def test_an_episode_runs_on_every_cell(cell: Cell) -> None:
    obs = cell.reset(SEED)
    episode = Episode(cell, make_policy("random"), seed=SEED, max_ops=2)
    steps = list(episode.run(obs))
    assert episode.status == "done" and 1 <= len(steps) <= 2
    assert [t.index for t in steps] == list(range(len(steps)))
    for t in steps:
        assert (t.next_observation is not None) == t.ok
        if t.ok:
            assert t.reward == pytest.approx(
                (t.next_seen.coverage - t.seen.coverage) / (1 - t.seen.coverage))
        assert (t.snapshot is not None) == isinstance(cell, Snapshots)


def test_snapshots_restore_the_exact_state(cell: Cell) -> None:
    if not isinstance(cell, Snapshots):
        pytest.skip(f"the {cell.kind} cell has no snapshots: a takeover resumes from its camera")
    obs = cell.reset(SEED)
    snap = cell.snapshot()
    action = centre_pull(cell, obs.image)
    first = cell.execute(action)
    moved = cell.observe().image
    cell.restore(snap)
    assert np.array_equal(cell.observe().image, obs.image)
    again = cell.execute(action)  # and the same operation does the same thing again
    assert again.travel_m == first.travel_m
    assert np.array_equal(cell.observe().image, moved)


def test_fault_drills_are_survived_and_reported(cell: Cell) -> None:
    if not isinstance(cell, FaultDrills):
        pytest.skip(f"the {cell.kind} cell has no fault drills")
    obs = cell.reset(SEED)
    cell.inject_fault("unreachable")
    out = cell.execute(centre_pull(cell, obs.image))
    assert out.stop_reason == "unreachable" and "fault drill" in (out.error or "")
    cell.inject_fault("nan")
    out = cell.execute(centre_pull(cell, obs.image))
    assert not out.ok and out.stop_reason == "unstable"
    with pytest.raises(ValueError, match="unknown fault"):
        cell.inject_fault("fire")
    again = cell.reset(SEED)  # a reset recovers: the same start, and operations work again
    assert np.array_equal(again.image, obs.image)
    assert cell.execute(centre_pull(cell, again.image)).ok


def test_frames_and_records_follow_an_operation(cell: Cell) -> None:
    if not isinstance(cell, FrameSource) or not isinstance(cell, Records):
        pytest.skip(f"the {cell.kind} cell gives no 3-D frames")
    obs = cell.reset(SEED)
    seen: list[str] = []
    cell.set_frame_hook(lambda c: seen.append(c.phase))
    cell.start_recording(10.0)
    assert cell.execute(centre_pull(cell, obs.image)).ok
    record = cell.stop_recording()
    cell.set_frame_hook(None)
    phases = [p for i, p in enumerate(seen) if i == 0 or p != seen[i - 1]]
    assert phases[:4] == ["start", "press", "pull", "release"] and "settle" in phases
    assert record is not None and record.usable


def test_the_oracle_comes_from_the_cell(cell: Cell) -> None:
    if not isinstance(cell, OracleAccess):
        pytest.skip(f"the {cell.kind} cell has no oracle")
    obs = cell.reset(SEED)
    seen = Seeing()(obs)
    action = cell.oracle(spacing_px=12, band_px=12).act(seen, np.random.default_rng(0))
    assert tuple(action.left) in {tuple(map(float, p)) for p in seen.candidates.left}
    assert np.array_equal(cell.observe().image, obs.image)  # its rollouts leave no trace
