"""The safety layer no policy can bypass: every target any controller streams to a cell's arms
passes through `SafeDualArm`, which wraps the cell's `DualArm`.

- **Workspace**: each arm's pad stays inside its box above the table (table frame). A target
  outside it halts the arms and raises `WorkspaceViolation` before anything moves.
- **Speed and acceleration**: a streamed target (`servo`) may move the pad at most
  ``max_speed_m_s`` × the control period from the last one, and change that step by at most
  ``max_accel_m_s2`` × period². A larger jump halts the arms (`SpeedLimit`): a controller bug
  or a corrupted target cannot fling an arm.
- **Force**: a pad force above ``max_force_n`` (well above the pull's 2.5 N) halts the arms and
  raises `ForceLimit` from the read that saw it and from the next command.
- **Stop**: `stop(reason)` may be called from any thread (the worker's stop watcher, which hears
  `POST /api/cells/stop`). It latches, halts the arms through the driver's own ``halt()`` at
  once (a streaming driver then holds its position at its next period), and every later command
  raises `Stopped` until `clear()`.
- **Dry run**: commands are checked as usual but never reach the arms; the layer answers with
  the positions it was asked for, so a whole job can be rehearsed against a live cell.

The slave-mode watchdog (a missed servo period stops the arm) belongs to the driver and the
controller it talks to; this layer is what a driver cannot know: the cell's geometry and its
people.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from flatcell.control.arms import SIDES, DualArm

# A pad within a millimetre of a limit is inside it: targets are computed in floating point.
TOLERANCE_M = 1e-3


class SafetyStop(RuntimeError):
    """A command was refused or the arms were halted; ``reason`` is the stop reason a step
    records (workspace, speed, force_limit, stopped)."""

    reason = "safety"


class WorkspaceViolation(SafetyStop):
    reason = "workspace"


class SpeedLimit(SafetyStop):
    reason = "speed"


class ForceLimit(SafetyStop):
    reason = "force_limit"


class Stopped(SafetyStop):
    reason = "stopped"


Box = tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class SafetyLimits:
    """What every cell's arms may do. The default boxes cover the simulated cell's reach above
    its table (z from the table top to 0.6 m); a real cell sets its own from configuration."""

    workspace: dict[str, Box] = field(default_factory=lambda: {
        "left": ((-0.75, -0.5, 0.0), (0.25, 0.5, 0.6)),
        "right": ((-0.25, -0.5, 0.0), (0.75, 0.5, 0.6)),
    })
    # Streamed targets. The pull runs at 0.1 m/s a pad; the fastest the controller streams is
    # its lift after release (5 cm in 50 ms, from rest): a jump, not a profile, trips these.
    max_speed_m_s: float = 1.5
    max_accel_m_s2: float = 300.0
    max_force_n: float = 15.0  # six times the pull's target force
    dry_run: bool = False

    def __post_init__(self) -> None:
        for side in SIDES:
            if side not in self.workspace:
                raise ValueError(f"the workspace has no box for the {side} arm")
            lo, hi = self.workspace[side]
            if not all(a < b for a, b in zip(lo, hi, strict=True)):
                raise ValueError(f"the {side} arm's workspace box {lo}–{hi} is empty")
        if self.max_speed_m_s <= 0 or self.max_accel_m_s2 <= 0 or self.max_force_n <= 0:
            raise ValueError("speed, acceleration and force limits must be positive")


def parse_box(text: str) -> Box:
    """``"x0,y0,z0,x1,y1,z1"`` (metres, table frame) → the box's two corners."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"workspace box {text!r} is not six numbers x0,y0,z0,x1,y1,z1") from None
    if len(v) != 6:
        raise ValueError(f"workspace box {text!r} is not six numbers x0,y0,z0,x1,y1,z1")
    return (v[0], v[1], v[2]), (v[3], v[4], v[5])


class SafeDualArm:
    """A `DualArm` that checks every command against `SafetyLimits` before the arms see it."""

    def __init__(self, arms: DualArm, limits: SafetyLimits = SafetyLimits(), *,
                 table_z: float = 0.0) -> None:
        self.inner = arms
        self.limits = limits
        self.table_z = table_z
        self._stop = threading.Event()
        self._stop_reason = ""
        self._fault: SafetyStop | None = None
        self._last: dict[str, np.ndarray] = {}  # the last target of each arm
        self._step: dict[str, np.ndarray] = {}  # the last streamed step of each arm
        self._dry: dict[str, np.ndarray] = {}  # where a dry run's pads "are"
        self.peak_force_n = 0.0  # the largest pad force seen since the last clear

    # ---- stop ----------------------------------------------------------------------------
    def stop(self, reason: str) -> None:
        """Halt every arm now (any thread) and refuse every command until `clear`."""
        self._stop_reason = reason
        self._stop.set()
        self._halt()

    def clear(self) -> None:
        """Lift a stop and a fault (a new trial begins); a driver that holds after a halt
        takes targets again (its ``resume()``)."""
        self._stop.clear()
        self.clear_fault()
        resume = getattr(self.inner, "resume", None)
        if callable(resume):
            resume()

    def clear_fault(self) -> None:
        """Lift a fault (a force, speed or workspace refusal) but not a stop: the next
        operation may run, a stopped cell stays stopped."""
        had = self._fault is not None
        self._fault = None
        self._last.clear()
        self._step.clear()
        self.peak_force_n = 0.0
        resume = getattr(self.inner, "resume", None)
        if had and not self._stop.is_set() and callable(resume):
            resume()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def _halt(self) -> None:
        halt = getattr(self.inner, "halt", None)
        if callable(halt):
            halt()

    def _refuse(self, error: SafetyStop) -> SafetyStop:
        self._fault = error
        self._halt()
        return error

    @contextmanager
    def _a_stop_wins(self) -> Iterator[None]:
        """A driver call that fails because a stop from another thread halted the arms
        meanwhile (the stop came after `_check_stop` let the command through) raises the
        stop, not the driver's refusal: the operation ends `stopped`, as it does when the stop
        comes a moment earlier."""
        try:
            yield
        except Exception as exc:
            if self._stop.is_set():
                raise Stopped(f"stopped: {self._stop_reason}") from exc
            raise

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise Stopped(f"stopped: {self._stop_reason}")
        if self._fault is not None:
            raise self._fault

    # ---- checks --------------------------------------------------------------------------
    def _check_workspace(self, side: str, p: np.ndarray) -> None:
        lo, hi = (np.asarray(c, dtype=float) for c in self.limits.workspace[side])
        lo = lo + np.array([0.0, 0.0, self.table_z]) - TOLERANCE_M
        hi = hi + np.array([0.0, 0.0, self.table_z]) + TOLERANCE_M
        if not (np.all(np.isfinite(p)) and np.all(p >= lo) and np.all(p <= hi)):
            raise self._refuse(WorkspaceViolation(
                f"the {side} pad's target {np.round(p, 4).tolist()} m is outside its workspace "
                f"{np.round(lo, 3).tolist()}–{np.round(hi, 3).tolist()} m"))

    def _check_stream(self, side: str, p: np.ndarray) -> None:
        dt = self.control_period_s
        last = self._last.get(side)
        if last is None:
            last = self.tool_position(side)
        step = p - last
        if float(np.linalg.norm(step)) > self.limits.max_speed_m_s * dt + TOLERANCE_M * 1e-3:
            raise self._refuse(SpeedLimit(
                f"the {side} pad's target moves {np.linalg.norm(step) * 1000:.1f} mm in one "
                f"{dt * 1000:.1f} ms period: over {self.limits.max_speed_m_s} m/s"))
        previous = self._step.get(side)
        if previous is not None and float(np.linalg.norm(step - previous)) > \
                self.limits.max_accel_m_s2 * dt * dt + 1e-6:
            raise self._refuse(SpeedLimit(
                f"the {side} pad's streamed step changes by "
                f"{np.linalg.norm(step - previous) * 1000:.2f} mm in one period: over "
                f"{self.limits.max_accel_m_s2} m/s²"))
        self._step[side] = step

    # ---- DualArm -------------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        return self.inner.control_period_s

    def tool_position(self, side: str) -> np.ndarray:
        if self.limits.dry_run and side in self._dry:
            return self._dry[side].copy()
        return self.inner.tool_position(side)

    def travel(self, targets: Mapping[str, np.ndarray]) -> None:
        self._check_stop()
        clean = {s: np.asarray(p, dtype=float) for s, p in targets.items()}
        for side, p in clean.items():
            self._check_workspace(side, p)
        if self.limits.dry_run:
            self._dry.update({s: p.copy() for s, p in clean.items()})
        else:
            with self._a_stop_wins():
                self.inner.travel(clean)
        self._check_stop()  # a stop during the move
        for side, p in clean.items():
            self._last[side] = p
            self._step.pop(side, None)  # the stream starts from rest

    def servo(self, targets: Mapping[str, np.ndarray]) -> None:
        self._check_stop()
        clean = {s: np.asarray(p, dtype=float) for s, p in targets.items()}
        for side, p in clean.items():
            self._check_workspace(side, p)
            self._check_stream(side, p)
        if self.limits.dry_run:
            self._dry.update({s: p.copy() for s, p in clean.items()})
        else:
            with self._a_stop_wins():
                self.inner.servo(clean)
        self._last.update(clean)

    def tick(self, n: int = 1) -> None:
        self._check_stop()
        if self.limits.dry_run:
            time.sleep(self.control_period_s * n)
        else:
            with self._a_stop_wins():
                self.inner.tick(n)
        self._check_stop()
        for side in SIDES:  # a force the pull did not ask for (during a move, a hold)
            self._check_force(side, self.inner.wrench(side))

    def _check_force(self, side: str, w: np.ndarray) -> None:
        force = float(np.linalg.norm(np.asarray(w, dtype=float)[:3]))
        self.peak_force_n = max(self.peak_force_n, force)
        if force > self.limits.max_force_n:
            raise self._refuse(ForceLimit(
                f"the {side} pad feels {force:.1f} N, over the {self.limits.max_force_n} N "
                "limit (FLATCELL_SAFETY_MAX_FORCE_N): the pull is aborted"))

    def wrench(self, side: str) -> np.ndarray:
        if self.limits.dry_run:
            return np.zeros(6)
        w = self.inner.wrench(side)
        self._check_force(side, w)
        return w

    def joint_positions(self, side: str) -> np.ndarray:
        return self.inner.joint_positions(side)

    def grip(self, side: str) -> None:
        self._check_stop()
        if not self.limits.dry_run:
            self.inner.grip(side)

    def release(self, side: str) -> None:
        # Always allowed: letting go is what a halted cell should do.
        if not self.limits.dry_run:
            self.inner.release(side)

    def go_home(self) -> None:
        self._check_stop()
        if not self.limits.dry_run:
            self.inner.go_home()
        self._last.clear()
        self._step.clear()
        self._dry.clear()

    def surface_height(self, xy: np.ndarray) -> float | None:
        return self.inner.surface_height(xy)

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if callable(close):
            close()
