"""The safety layer on the simulated cell's own arms: limits no controller command passes, a
stop from another thread, a dry run that moves nothing."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest

from flatcell.cell import Action
from flatcell.control.safety import (
    SafeDualArm,
    SafetyLimits,
    SpeedLimit,
    Stopped,
    WorkspaceViolation,
    parse_box,
)
from flatcell.perception import perceive
from sim.cell import OperationConfig, SimCell
from tests.helpers import shared_sim_library

pytestmark = pytest.mark.heavy


@pytest.fixture(scope="module")
def cell() -> Iterator[SimCell]:
    c = SimCell("I", library=shared_sim_library())
    yield c
    c.close()


def middle_action(cell: SimCell) -> Action:
    seen = perceive(cell.observe().image, full_area_px=cell.full_area_px)
    c = seen.candidates
    return Action(left=tuple(map(float, c.left[len(c.left) // 2])),
                  right=tuple(map(float, c.right[len(c.right) // 2])))


def test_a_target_outside_the_workspace_is_refused_before_anything_moves(cell: SimCell) -> None:
    cell.reset(5001)
    safe = SafeDualArm(cell.arms)
    before = cell.arms.tool_position("left")
    with pytest.raises(WorkspaceViolation, match=r"left pad's target .* outside its workspace"):
        safe.travel({"left": np.array([-0.2, 0.0, -0.05])})  # under the table
    assert np.array_equal(cell.arms.tool_position("left"), before)
    with pytest.raises(WorkspaceViolation):  # and it stays refused until cleared
        safe.travel({"left": before})
    safe.clear_fault()
    safe.travel({"left": before})


def test_a_streamed_jump_is_refused(cell: SimCell) -> None:
    cell.reset(5001)
    safe = SafeDualArm(cell.arms)
    start = np.array([-0.2, 0.0, 0.05])
    safe.travel({"left": start})
    safe.servo({"left": start + [0.0, 0.0, -0.001]})  # 1 mm in 4 ms: 0.25 m/s
    with pytest.raises(SpeedLimit, match=r"over 1\.5 m/s"):
        safe.servo({"left": start + [0.05, 0.0, -0.001]})  # 5 cm in one period
    assert np.allclose(cell.arms.tool_position("left"), start + [0.0, 0.0, -0.001])


def test_a_sudden_change_of_step_is_refused(cell: SimCell) -> None:
    cell.reset(5001)
    safe = SafeDualArm(cell.arms, SafetyLimits(max_accel_m_s2=10.0))
    p = np.array([-0.2, 0.0, 0.05])
    safe.travel({"left": p})
    safe.servo({"left": p + [0.0, 0.0, 0.0001]})
    with pytest.raises(SpeedLimit, match="m/s²"):
        safe.servo({"left": p + [0.0, 0.0, 0.0021]})  # 0.1 → 2 mm a period at once


def test_a_force_over_the_limit_aborts_the_pull() -> None:
    """The pull's press reaches 3 N: with the limit at 1 N the operation ends force_limit."""
    strict = SimCell("I", operation=OperationConfig(safety=SafetyLimits(max_force_n=1.0)),
                     library=shared_sim_library())
    try:
        strict.reset(5001)
        out = strict.execute(middle_action(strict))
        assert not out.ok and out.stop_reason == "force_limit"
        assert "over the 1.0 N limit" in (out.error or "")
        # Let go and home: a later operation may run (the limit stays).
        assert not strict.data.eq_active.any()
    finally:
        strict.close()


def test_the_default_limits_leave_the_shipped_operation_alone(cell: SimCell) -> None:
    cell.reset(5003)
    out = cell.execute(middle_action(cell))
    assert out.ok and out.stop_reason in ("force", "travel")
    assert 0 < cell.safety.peak_force_n < cell.safety.limits.max_force_n / 2


def test_a_stop_from_another_thread_halts_the_operation_and_latches(cell: SimCell) -> None:
    cell.reset(5002)
    action = middle_action(cell)
    ticks = 0
    inner_tick = cell.arms.tick

    def counting(n: int = 1) -> None:
        nonlocal ticks
        ticks += n
        if ticks == 40:  # mid-operation: a person presses Stop
            threading.Thread(target=cell.stop, args=("stopped by sam: test",)).start()
        inner_tick(n)

    cell.arms.tick = counting  # type: ignore[method-assign]
    try:
        out = cell.execute(action)
    finally:
        del cell.arms.tick
    assert not out.ok and out.stop_reason == "stopped" and "sam" in (out.error or "")
    assert ticks <= 40 + 5  # it ended at once, not after the pull
    with pytest.raises(Stopped):  # the cell refuses to move until its next reset
        cell.safety.travel({"left": np.array([-0.2, 0.0, 0.05])})
    again = cell.execute(action)
    assert again.stop_reason == "stopped"
    cell.reset(5002)
    assert cell.execute(action).ok


def test_a_dry_run_streams_nothing_to_the_arms(cell: SimCell) -> None:
    cell.reset(5001)
    dry = SafeDualArm(cell.arms, replace(SafetyLimits(), dry_run=True))
    before = {s: cell.arms.tool_position(s) for s in ("left", "right")}
    target = np.array([-0.2, 0.05, 0.05])
    dry.travel({"left": target})
    dry.servo({"left": target + [0.0, 0.0, -0.001]})
    dry.tick(3)
    assert np.allclose(dry.tool_position("left"), target + [0.0, 0.0, -0.001])
    assert all(np.array_equal(cell.arms.tool_position(s), before[s]) for s in before)
    assert np.array_equal(dry.wrench("left"), np.zeros(6))
    with pytest.raises(WorkspaceViolation):  # checked all the same
        dry.travel({"left": np.array([5.0, 0.0, 0.1])})


def test_limits_refuse_nonsense() -> None:
    assert parse_box("-1,-1,0,1,1,0.5") == ((-1.0, -1.0, 0.0), (1.0, 1.0, 0.5))
    with pytest.raises(ValueError, match="six numbers"):
        parse_box("1,2,3")
    with pytest.raises(ValueError, match="empty"):
        SafetyLimits(workspace={"left": ((0, 0, 0), (0, 1, 1)), "right": ((0, 0, 0), (1, 1, 1))})
    with pytest.raises(ValueError, match="positive"):
        SafetyLimits(max_force_n=0)
