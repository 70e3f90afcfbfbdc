"""The cell contract: what every simulated or real dual-arm cell is, and what only some can do.

Every cell: ``reset(seed, fabric, tier, appearance, shape) → Observation`` (a start: the simulator
makes a seeded one, a real cell waits for the operator's cloth), ``observe() → Observation``
(the top image, its calibration, the flat cloth's area and the empty table's model when one
was captured), ``execute(action) → Outcome`` (one press-and-pull).

Capabilities, checked with ``isinstance`` by whoever needs them (the worker, benches):
``Snapshots`` (save and restore the exact state: takeovers resume mid-trial), ``FaultDrills``
(inject a failure on purpose), ``FrameSource`` (a hook per physics frame, for the 3-D viewer),
``Records`` (a 3-D record of each operation, for replays) and ``OracleAccess`` (a demonstrator
that uses what only a simulator knows). A cell without ``Snapshots`` resumes a trial from what
its camera sees now.

This package never imports a cell's implementation; the apps pick one (worker/cells.py).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from flatcell.calibration import Calibration
from flatcell.vision.background import BackgroundModel

if TYPE_CHECKING:
    from flatcell.policies import Policy


class CellUnstable(RuntimeError):
    """The simulation blew up (NaN or runaway velocities); the cell needs a reset."""


@dataclass(frozen=True)
class Observation:
    image: np.ndarray  # H×W×3 uint8 RGB, top-down
    calibration: Calibration
    full_area_px: int  # the flat cloth's area in this camera's pixels: coverage's denominator
    info: dict[str, Any] = field(default_factory=dict)  # e.g. the sim's geometric coverage
    # The empty table as this camera sees it, when one was captured (flatcell.vision.background):
    # perception then segments against it; without one, the paper's white-on-black pipeline.
    background: BackgroundModel | None = None


@dataclass(frozen=True)
class Action:
    """Two manipulation points in image pixels (x, y): the left arm's, then the right arm's.

    ``table_m`` is where they lie on the table (metres, (2, 3)), filled in once by `located`
    so that the viewer, the cell and the step row share one conversion.
    """

    left: tuple[float, float]
    right: tuple[float, float]
    table_m: np.ndarray | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_array(cls, a: np.ndarray | list[float]) -> Action:
        x1, y1, x2, y2 = (float(v) for v in a)
        return cls(left=(x1, y1), right=(x2, y2))

    def as_array(self) -> np.ndarray:
        return np.array([*self.left, *self.right], dtype=float)

    def located(self, calibration: Calibration) -> Action:
        """The same action with its table points. Raises OffTable."""
        return replace(self, table_m=calibration.pixel_to_table(
            np.array([self.left, self.right], dtype=float)))

    def table_points(self, calibration: Calibration) -> np.ndarray:
        return self.table_m if self.table_m is not None else self.located(calibration).table_m  # type: ignore[return-value]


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
    """What every cell has. ``kind`` names it in step rows and logs (sim, real)."""

    kind: str

    @property
    @abstractmethod
    def calibration(self) -> Calibration: ...

    @property
    @abstractmethod
    def full_area_px(self) -> int:
        """The flat cloth's area in image pixels, measured as observations are."""

    @abstractmethod
    def reset(self, seed: int, fabric: str = "I", tier: str = "buckles",
              appearance: str = "clean", shape: str = "square") -> Observation:
        """A start. ``appearance`` names a set of sim/appearance.py (the picture varied with
        the seed); a cell whose picture cannot be varied accepts only "clean". ``shape``
        names the cut piece (sim/shapes.py): the simulator makes it, a real cell's operator
        lays it."""

    @abstractmethod
    def observe(self) -> Observation: ...

    @abstractmethod
    def execute(self, action: Action) -> Outcome: ...

    @abstractmethod
    def stop(self, reason: str) -> None:
        """Halt the arms now, from any thread (a person's stop): the running operation ends
        with stop_reason "stopped" and the cell refuses to move until its next reset. Every
        cell's arms pass a `flatcell.control.safety.SafeDualArm`, which does this."""

    def close(self) -> None:  # noqa: B027 - optional
        """Release renderers, cameras, drivers."""


@runtime_checkable
class Snapshots(Protocol):
    """The cell's exact state as bytes (~10 kB for the sim), and back: a takeover by any worker
    resumes a trial after its last stored step."""

    def snapshot(self) -> bytes: ...
    def restore(self, snapshot: bytes) -> None: ...


@runtime_checkable
class FaultDrills(Protocol):
    """Failures on purpose, to test that they are survived and recorded."""

    def inject_fault(self, kind: str = "nan") -> None: ...


@runtime_checkable
class FrameSource(Protocol):
    """A hook called every few physics steps with the cell (3-D viewers, cancellation)."""

    def set_frame_hook(self, hook: Callable[[Any], None] | None) -> None: ...


@runtime_checkable
class Records(Protocol):
    """A light 3-D record of what the cell does, per operation (replays)."""

    def start_recording(self, fps: float) -> None: ...
    def stop_recording(self) -> Recording | None: ...


@runtime_checkable
class OracleAccess(Protocol):
    """A demonstrator that sees what only a simulator knows (labels, the Table 2 oracle)."""

    def oracle(self, *, spacing_px: int, band_px: int) -> Policy: ...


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
    def show_decision(self, calibration: Calibration, *, action: Action,
                      candidates_px: tuple[np.ndarray, np.ndarray] | None = None,
                      pn_map: np.ndarray | None = None) -> None: ...
    def play_files(self, clips: list[tuple[Path, str, np.ndarray | None]]) -> None: ...
    @property
    def replaying(self) -> bool: ...  # a replay plays (until it ends or Back to live)
    def close(self) -> None: ...


def reward(coverage_before: float, coverage_after: float, *, min_gap: float = 0.01) -> float:
    """R = (A_after − A_before) / (A_full − A_before), with coverages as A / A_full.

    An already (nearly) flat start would divide by ~0: the gap to full coverage is floored
    at ``min_gap``, so R stays bounded and still rewards keeping the cloth flat.
    """
    return (coverage_after - coverage_before) / max(1.0 - coverage_before, min_gap)


SUCCESS_COVERAGE = 0.95
