"""The dual-arm protocol: what the press-and-pull controller needs from two arms with pads.

A cell's arms implement it: the simulated VS-087 pair on MuJoCo + Pinocchio (sim/dual_arm.py),
a vendor driver for the real ones (see the README for what such a driver must do).

Units and frames: metres, seconds, newtons, in the table frame (world: z up, the table top at
the calibration's ``table_z``). A tool's position is its pad's contact face centre; the pad
always points straight down (the controller never asks for another orientation).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np

SIDES = ("left", "right")


class Unreachable(RuntimeError):
    """A tool pose the arm cannot take (no inverse-kinematics solution, joint limits)."""


@runtime_checkable
class DualArm(Protocol):
    """Two arms with pads, commanded one control period at a time."""

    @property
    def control_period_s(self) -> float:
        """How long one `tick` lasts (the sim's time step; the driver's servo period)."""

    def tool_position(self, side: str) -> np.ndarray:
        """(3,) where the pad is now."""

    def travel(self, targets: Mapping[str, np.ndarray]) -> None:
        """Free-space move of the named tools to these positions, blocking until they are
        there (no contact expected). Raises Unreachable."""

    def servo(self, targets: Mapping[str, np.ndarray]) -> None:
        """Set the named tools' position targets for the next tick (small steps, in contact).
        Raises Unreachable."""

    def tick(self, n: int = 1) -> None:
        """Let n control periods pass with the current targets."""

    def wrench(self, side: str) -> np.ndarray:
        """(6,) force (N) and torque (N·m, about the pad's face centre) that the cloth and the
        table exert on the pad, in the table frame, gravity and pad weight removed."""

    def joint_positions(self, side: str) -> np.ndarray:
        """The arm's joint angles (rad), base to flange."""

    def grip(self, side: str) -> None:
        """The pad takes hold of what it presses (a real soft pad: friction; nothing to do)."""

    def release(self, side: str) -> None:
        """The pad lets go."""

    def go_home(self) -> None:
        """Both arms back to their home poses, out of the camera's view."""

    def surface_height(self, xy: np.ndarray) -> float | None:
        """The top of the cloth under a table point if the cell knows it (the simulator does),
        else None: the controller then starts its descent from a fixed search height."""
