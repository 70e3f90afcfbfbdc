"""Dual-arm control shared by every cell: the arm protocol and the press-and-pull controller."""

from flatcell.control.arms import SIDES, DualArm, Unreachable
from flatcell.control.press_pull import TARGET_FORCE_N, PressPull, PressPullConfig, PullResult

__all__ = ["SIDES", "TARGET_FORCE_N", "DualArm", "PressPull", "PressPullConfig", "PullResult",
           "Unreachable"]
