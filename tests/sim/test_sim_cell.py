"""The simulated cell's physics and determinism (the contract every cell keeps is in
tests/test_cell_contract.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flatcell.cell import Action, CellUnstable, reward
from flatcell.control import PressPullConfig
from flatcell.control.safety import SafetyLimits
from flatcell.perception import perceive
from flatcell.vision.segment import segment
from sim.cell import OperationConfig, SimCell
from sim.oracle import Oracle
from sim.states import VERTEX_RADIUS_M, Band, buckle
from tests.helpers import shared_sim_library

pytestmark = pytest.mark.heavy


def coverage(cell: SimCell, image: np.ndarray) -> float:
    return segment(image).coverage(cell.full_area_px)


def test_same_seed_same_start_and_same_trajectory() -> None:
    a, b = SimCell("I"), SimCell("I")
    oa, ob = a.reset(5), b.reset(5)
    assert np.array_equal(oa.image, ob.image)
    action = Action(left=(100.0, 128.0), right=(156.0, 128.0))
    ra, rb = a.execute(action), b.execute(action)
    assert ra.stop_reason == rb.stop_reason and ra.travel_m == rb.travel_m
    assert np.array_equal(ra.force_trace, rb.force_trace)
    assert np.array_equal(a.observe().image, b.observe().image)
    assert np.array_equal(a.cloth(), b.cloth())
    a.close()
    b.close()


def test_different_seeds_give_different_starts(cell: SimCell) -> None:
    images = [cell.reset(s).image for s in (1, 2, 3)]
    assert not np.array_equal(images[0], images[1])
    assert not np.array_equal(images[1], images[2])


@pytest.mark.parametrize("seed", [0, 7])
def test_observations_are_finite_and_coverage_agrees_with_geometry(cell: SimCell,
                                                                  seed: int) -> None:
    obs = cell.reset(seed)
    assert obs.image.dtype == np.uint8 and obs.image.shape == (256, 256, 3)
    assert np.isfinite(cell.cloth()).all()
    rendered = coverage(cell, obs.image)
    assert 0.55 <= rendered <= 0.95
    assert rendered == pytest.approx(obs.info["geometric_coverage"], abs=0.02)


def test_calibration_round_trip_in_the_cell(cell: SimCell) -> None:
    px = np.random.default_rng(0).uniform(20, 236, size=(200, 2))
    back = cell.calibration.world_to_pixel(cell.calibration.pixel_to_table(px))
    assert np.abs(back - px).max() < 0.5
    # The cloth's flat area, measured through the camera, is what the calibration predicts.
    side_px = 0.35 / cell.calibration.metres_per_pixel_at_table()
    assert cell.full_area_px == pytest.approx(side_px**2, rel=0.05)


def test_reward_matches_the_definition_and_a_flat_start_is_bounded() -> None:
    assert reward(0.6, 0.9) == pytest.approx((0.9 - 0.6) / (1 - 0.6))
    assert reward(0.8, 0.7) == pytest.approx(-0.5)
    assert np.isfinite(reward(1.0, 1.0)) and reward(1.0, 1.0) == 0.0
    assert abs(reward(0.999, 0.99)) <= 1.0


def one_buckle(cell: SimCell) -> np.ndarray:
    """A straight buckle along y through the middle: 6 cm of cloth in a 4 cm chord."""
    band = Band(centre=0.0, chord=0.04, compression=0.06, taper=0.0)
    mapped = np.array([buckle(float(x), [band], 0.0) for x in cell.rest_xy[:, 0]])
    return np.column_stack([mapped[:, 0], cell.rest_xy[:, 1], VERTEX_RADIUS_M + mapped[:, 1]])


def test_a_pull_across_a_known_buckle_flattens_it_and_stops_at_2_5_n(cell: SimCell) -> None:
    obs = cell.reset_to(one_buckle(cell))
    before = coverage(cell, obs.image)
    assert before < 0.90
    u = cell.calibration.world_to_pixel(np.array([[-0.09, 0.0, 0.0], [0.09, 0.0, 0.0]]))
    outcome = cell.execute(Action(left=tuple(u[0]), right=tuple(u[1])))
    after = coverage(cell, cell.observe().image)
    assert outcome.ok and outcome.stop_reason == "force"
    assert outcome.peak_force_n >= 2.5 and outcome.force_trace[-1, 1] >= 2.5
    assert outcome.travel_m > 0.015  # the buckle's slack was pulled out first
    assert after > before + 0.08 and after >= 0.95


def test_the_travel_limit_stops_a_pull_that_never_reaches_the_force() -> None:
    # The safety layer's force limit would abort this pull first (the next test): lifted here.
    weak = SimCell("I", operation=OperationConfig(
        motion=PressPullConfig(target_force_n=1e6, travel_limit_m=0.03),
        safety=SafetyLimits(max_force_n=1e6)), library=shared_sim_library())
    weak.reset(2)
    outcome = weak.execute(Action(left=(100.0, 128.0), right=(156.0, 128.0)))
    assert outcome.stop_reason == "travel" and outcome.travel_m == pytest.approx(0.03, abs=1e-3)
    weak.close()


def test_the_force_limit_aborts_a_pull_that_pulls_on_past_its_target() -> None:
    """A controller that would pull on and on (no force target): the safety layer halts it
    at FLATCELL_SAFETY_MAX_FORCE_N, lets go and sends the arms home."""
    runaway = SimCell("I", operation=OperationConfig(
        motion=PressPullConfig(target_force_n=1e6, travel_limit_m=0.03)),
        library=shared_sim_library())
    runaway.reset(2)
    outcome = runaway.execute(Action(left=(100.0, 128.0), right=(156.0, 128.0)))
    assert not outcome.ok and outcome.stop_reason == "force_limit"
    assert "over the 15.0 N limit" in (outcome.error or "")
    assert not runaway.data.eq_active.any()  # let go
    assert all(np.allclose(runaway.q[s], runaway.arms.q_home[s]) for s in ("left", "right"))
    runaway.close()


def test_an_unstable_step_is_reported_never_returned_as_an_image(cell: SimCell) -> None:
    start = cell.reset(3)
    cell.data.qvel[cell.index.vert_dadr[40]] = np.nan  # what a blown-up solver leaves behind
    outcome = cell.execute(Action(left=(100.0, 128.0), right=(156.0, 128.0)))
    assert not outcome.ok and outcome.stop_reason == "unstable"
    assert "NaN" in (outcome.error or "") and "BADQVEL" in (outcome.error or "")
    with pytest.raises(CellUnstable, match="needs a reset"):
        cell.observe()
    again = cell.reset(3)  # a reset recovers: the same start as before the blow-up
    assert np.array_equal(again.image, start.image)
    assert 0.55 <= coverage(cell, again.image) <= 0.95


def test_an_unreachable_point_is_refused_with_the_reason(cell: SimCell) -> None:
    start = cell.reset(4)
    far = cell.calibration.world_to_pixel(np.array([[0.45, 0.3, 0.0]]))[0]
    outcome = cell.execute(Action(left=tuple(far), right=(156.0, 128.0)))
    # Past the right arm's side: the safety layer's workspace refuses it before the arms'
    # IK is asked (which refuses it too: test_kinematics).
    assert not outcome.ok and outcome.stop_reason == "workspace"
    assert "outside its workspace" in (outcome.error or "")
    # Refused before any pad touched the cloth: the cell is as it was, the arms at home.
    assert np.array_equal(cell.observe().image, start.image)
    assert all(np.allclose(cell.q[s], cell.arms.q_home[s]) for s in ("left", "right"))


def test_the_oracle_beats_its_first_guess_and_leaves_the_state_alone(cell: SimCell) -> None:
    obs = cell.reset(0)
    before = cell.cloth()
    choice = Oracle(cell).choose(obs)
    assert np.array_equal(cell.cloth(), before)  # rollouts restore the saved state
    assert choice.coverage_after >= 0.95 and 1 <= choice.tries <= 4
    cands = perceive(obs.image, full_area_px=cell.full_area_px).candidates
    assert tuple(choice.action.left) in {tuple(map(float, p)) for p in cands.left}
    assert tuple(choice.action.right) in {tuple(map(float, p)) for p in cands.right}


def test_the_state_library_gives_the_same_start_and_trajectory(tmp_path) -> None:  # type: ignore[no-untyped-def]
    fresh = SimCell("I", library=tmp_path)
    first = fresh.reset(6)
    (stored,) = tmp_path.rglob("6.npz")
    again = SimCell("I", library=tmp_path)
    loaded = again.reset(6)
    assert np.array_equal(first.image, loaded.image)
    # Loaded, not regenerated: a state put in the library's place is the one a reset gives.
    state = np.load(stored)["state"]
    np.savez(stored, state=np.where(np.arange(state.size) == 0, state + 1e-3, state))
    third = SimCell("I", library=tmp_path)
    third.reset(6)
    assert third.save_state()[0] == state[0] + 1e-3
    third.close()
    action = Action(left=(100.0, 128.0), right=(156.0, 128.0))
    assert fresh.execute(action).travel_m == again.execute(action).travel_m
    assert np.array_equal(fresh.cloth(), again.cloth())
    fresh.close()
    again.close()
