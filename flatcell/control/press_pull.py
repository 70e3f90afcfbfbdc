"""One press-and-pull (paper §3.3.1), for any pair of arms that speaks `DualArm`.

Both pads go above their points, descend until each presses the cloth with the set normal
force (or reaches the floor height), take hold, and pull apart along the line between them
under admittance control in the internal-force frame Σ_int until the internal force reaches
2.5 N or the travel limit; then they hold, release and lift, and the arms go home. What the
cloth does afterwards (settling) is the cell's business.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatcell.control.arms import SIDES, DualArm

TARGET_FORCE_N = 2.5  # the paper's internal-force target


@dataclass(frozen=True)
class PressPullConfig:
    hover_m: float = 0.01  # pads start this far above the cloth under them
    search_height_m: float = 0.03  # above the table, where the cloth height is unknown
    descend_speed_m_s: float = 0.25
    descend_max_s: float = 0.8
    floor_m: float = 0.0025  # above the table: the pad face never goes lower
    press_force_n: float = 3.0  # normal force set point of the press
    pull_height_m: float = 0.0042  # pad face height while pulling: on the cloth, not into it
    hold_s: float = 0.02
    pull_speed_m_s: float = 0.2  # relative to the other pad: each pad moves half of this
    target_force_n: float = TARGET_FORCE_N
    travel_limit_m: float = 0.10  # per pad
    force_window_s: float = 0.04  # the internal force is averaged over this window
    ramp_s: float = 0.05  # the pull accelerates to full speed over this time
    lift_s: float = 0.05
    lift_m: float = 0.05


@dataclass
class PullResult:
    stop_reason: str  # force (the target was reached) or travel (the limit was)
    travel_m: float
    peak_force_n: float
    force_trace: np.ndarray  # (t_s since the operation began, N)
    timings_s: dict[str, float] = field(default_factory=dict)


def _no_phase(phase: str) -> None:
    return None


def _no_force(f_int: float) -> None:
    return None


class PressPull:
    """The controller. ``on_phase`` hears each phase as it begins (start, press, pull,
    release); ``on_force`` the internal force at each control period of the pull."""

    def __init__(self, arms: DualArm, config: PressPullConfig = PressPullConfig(), *,
                 table_z: float = 0.0, on_phase: Callable[[str], None] = _no_phase,
                 on_force: Callable[[float], None] = _no_force) -> None:
        self.arms = arms
        self.cfg = config
        self.table_z = table_z
        self.on_phase = on_phase
        self.on_force = on_force
        self._ticks = 0

    def _tick(self, n: int = 1) -> None:
        self.arms.tick(n)
        self._ticks += n

    def _force(self, side: str) -> np.ndarray:
        return np.asarray(self.arms.wrench(side), dtype=float)[:3]

    def hover_points(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """Where each pad waits before its descent: ``hover_m`` above the cloth under it."""
        out = {}
        for side, p in zip(SIDES, np.asarray(points, dtype=float), strict=True):
            z = self.arms.surface_height(p[:2])
            z = self.table_z + self.cfg.search_height_m if z is None else z + self.cfg.hover_m
            out[side] = np.array([p[0], p[1], z])
        return out

    def run(self, points: np.ndarray) -> PullResult:
        """Press and pull at two table points ((2, 3): left, right). Raises Unreachable (the
        arms are sent home first) and whatever the arms raise (e.g. CellUnstable)."""
        arms, dt = self.arms, self.arms.control_period_s
        timings: dict[str, float] = {}
        self._ticks = 0
        wall0 = time.perf_counter()
        self.on_phase("start")
        arms.travel(self.hover_points(points))
        self.on_phase("press")
        timings["approach"] = time.perf_counter() - wall0

        t = time.perf_counter()
        self._press(dt)
        timings["press"] = time.perf_counter() - t

        t = time.perf_counter()
        self.on_phase("pull")
        stop, travel, trace = self._pull(dt)
        timings["pull"] = time.perf_counter() - t

        t = time.perf_counter()
        self._release(dt)
        timings["release"] = time.perf_counter() - t
        forces = np.array(trace) if trace else np.zeros((0, 2))
        return PullResult(stop_reason=stop, travel_m=travel,
                          peak_force_n=float(forces[:, 1].max()) if len(forces) else 0.0,
                          force_trace=forces, timings_s=timings)

    def _press(self, dt: float) -> None:
        """Descend both pads at once until each presses with the set force or reaches the
        floor, take hold, and hold the gripped cloth with the pad face at the cloth's top (the
        pull then drags the cloth over the table instead of squeezing it against it)."""
        cfg, arms = self.cfg, self.arms
        floor = self.table_z + cfg.floor_m
        step_m = cfg.descend_speed_m_s * dt
        pressed = {side: False for side in SIDES}
        for _ in range(int(cfg.descend_max_s / dt)):
            moves = {}
            for side in SIDES:
                if pressed[side]:
                    continue
                p = arms.tool_position(side)
                if self._force(side)[2] >= cfg.press_force_n or p[2] <= floor:
                    pressed[side] = True
                    continue
                p[2] = max(p[2] - step_m, floor)
                moves[side] = p
            if moves:
                arms.servo(moves)
            if all(pressed.values()):
                break
            self._tick()
        holds = {}
        for side in SIDES:
            arms.grip(side)
            p = arms.tool_position(side)
            p[2] = max(p[2], self.table_z + cfg.pull_height_m)
            holds[side] = p
        arms.servo(holds)
        self._tick(max(1, int(round(cfg.hold_s / dt))))

    def _pull(self, dt: float) -> tuple[str, float, list[tuple[float, float]]]:
        """Pull apart along the line between the pads, in the internal-force frame Σ_int:
        admittance along the internal axis, ramped up from rest and slowed as the internal
        force nears the target."""
        cfg, arms = self.cfg, self.arms
        left, right = arms.tool_position("left"), arms.tool_position("right")
        axis = right[:2] - left[:2]
        span = float(np.linalg.norm(axis))
        u = axis / span if span > 1e-6 else np.array([1.0, 0.0])
        window = max(1, int(round(cfg.force_window_s / dt)))
        history: list[float] = []
        trace: list[tuple[float, float]] = []
        travel, stop = 0.0, "travel"
        while travel < cfg.travel_limit_m:
            f_l, f_r = self._force("left"), self._force("right")
            # Internal force: the part of the pads' forces that pulls them towards each other
            # (tension), averaged over both pads.
            history.append(0.5 * (float(f_l[:2] @ u) - float(f_r[:2] @ u)))
            f_int = float(np.mean(history[-window:]))
            self.on_force(f_int)
            trace.append((self._ticks * dt, f_int))
            if f_int >= cfg.target_force_n and len(history) >= window:
                stop = "force"
                break
            ramp = min(1.0, (len(history) * dt) / cfg.ramp_s)
            speed = 0.5 * cfg.pull_speed_m_s * ramp * float(
                np.clip(1.0 - f_int / cfg.target_force_n, 0.25, 1.0))
            step = speed * dt
            travel += step
            moves = {}
            for side, sign in (("left", -1.0), ("right", 1.0)):
                p = arms.tool_position(side)
                p[:2] += sign * step * u
                moves[side] = p
            arms.servo(moves)
            self._tick()
        self._tick(max(1, int(round(cfg.hold_s / dt))))
        return stop, travel, trace

    def _release(self, dt: float) -> None:
        cfg, arms = self.cfg, self.arms
        for side in SIDES:
            arms.release(side)
        self.on_force(0.0)
        self.on_phase("release")
        steps = max(1, int(round(cfg.lift_s / dt)))
        start = {side: arms.tool_position(side) for side in SIDES}
        for k in range(1, steps + 1):
            arms.servo({side: start[side] + np.array([0.0, 0.0, cfg.lift_m * k / steps])
                        for side in SIDES})
            self._tick()
        arms.go_home()
