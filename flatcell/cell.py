"""The Cell interface: a simulated or real dual-arm cell, as the worker and policies see it.

`reset(seed, fabric, tier) → Observation`, `observe() → Observation`, `execute(action) →
Outcome`. The simulated cell lives in `sim/` and is found through the registry, so this
package never imports it.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from flatcell.calibration import Calibration


class CellUnstable(RuntimeError):
    """The simulation blew up (NaN or runaway velocities); the cell needs a reset."""


@dataclass(frozen=True)
class Observation:
    image: np.ndarray  # H×W×3 uint8 RGB, top-down
    calibration: Calibration
    info: dict[str, Any] = field(default_factory=dict)  # e.g. the sim's geometric coverage


@dataclass(frozen=True)
class Action:
    """Two manipulation points in image pixels (x, y): the left arm's, then the right arm's."""

    left: tuple[float, float]
    right: tuple[float, float]

    @classmethod
    def from_array(cls, a: np.ndarray | list[float]) -> Action:
        x1, y1, x2, y2 = (float(v) for v in a)
        return cls(left=(x1, y1), right=(x2, y2))

    def as_array(self) -> np.ndarray:
        return np.array([*self.left, *self.right], dtype=float)


@dataclass
class Outcome:
    """What one press-and-pull did. ``ok`` is False when the motion could not be carried out."""

    ok: bool
    stop_reason: str  # force, travel, unreachable, unstable, off_table
    travel_m: float = 0.0
    peak_force_n: float = 0.0
    force_trace: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (t_s, N)
    timings_s: dict[str, float] = field(default_factory=dict)
    table_points: np.ndarray | None = None  # (2, 3) left, right in world metres
    error: str | None = None


class Cell(ABC):
    @property
    @abstractmethod
    def calibration(self) -> Calibration: ...

    @abstractmethod
    def reset(self, seed: int, fabric: str = "I", tier: str = "buckles") -> Observation: ...

    @abstractmethod
    def observe(self) -> Observation: ...

    @abstractmethod
    def execute(self, action: Action) -> Outcome: ...

    def start_recording(self, fps: float) -> None:  # noqa: B027 - optional
        """Start keeping a light 3-D record of what the cell does (for replays)."""

    def stop_recording(self) -> Recording | None:
        """The record since start_recording, or None if this cell keeps none."""
        return None

    def close(self) -> None:  # noqa: B027 - optional
        """Release renderers, drivers and so on."""


class Recording(ABC):
    """A step's 3-D record, as a cell made it; viewers of the same kind play it back."""

    @property
    @abstractmethod
    def usable(self) -> bool:
        """False when there is nothing worth replaying (no frames, or non-finite ones)."""

    @abstractmethod
    def save(self, path: Path) -> None: ...


class Viewer(Protocol):
    """A live 3-D view of a cell (the worker hosts it; see sim/viewer.py)."""

    port: int

    def on_frame(self, cell: Any) -> None: ...
    def show_status(self, **fields: Any) -> None: ...
    def show_observation(self, image: np.ndarray) -> None: ...
    def show_decision(self, calibration: Calibration, *, action_px: np.ndarray,
                      candidates_px: tuple[np.ndarray, np.ndarray] | None = None,
                      pn_map: np.ndarray | None = None) -> None: ...
    def play_files(self, clips: list[tuple[Path, str, np.ndarray | None]]) -> None: ...
    def close(self) -> None: ...


def reward(coverage_before: float, coverage_after: float, *, min_gap: float = 0.01) -> float:
    """R = (A_after − A_before) / (A_full − A_before), with coverages as A / A_full.

    An already (nearly) flat start would divide by ~0: the gap to full coverage is floored
    at ``min_gap``, so R stays bounded and still rewards keeping the cloth flat.
    """
    return (coverage_after - coverage_before) / max(1.0 - coverage_before, min_gap)


SUCCESS_COVERAGE = 0.95

CELLS = {"sim": "sim.cell:SimCell"}
VIEWERS = {"sim": "sim.viewer:CellViewer"}


def _load(registry: dict[str, str], what: str, kind: str) -> Any:
    try:
        module, _, cls = registry[kind].partition(":")
    except KeyError:
        raise ValueError(f"unknown {what} {kind!r}; choose from {sorted(registry)}") from None
    return getattr(importlib.import_module(module), cls)


def make_cell(kind: str = "sim", **kwargs: Any) -> Cell:
    """A cell by name, imported only when asked for (real cells register here too)."""
    return _load(CELLS, "cell", kind)(**kwargs)  # type: ignore[no-any-return]


def make_viewer(kind: str = "sim", **kwargs: Any) -> Viewer:
    """The 3-D viewer for a kind of cell (host, port, fps)."""
    return _load(VIEWERS, "viewer", kind)(**kwargs)  # type: ignore[no-any-return]
