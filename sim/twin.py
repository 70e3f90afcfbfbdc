"""A simulated cell seen the way a real one is: the RealCell's stand-in hardware.

The simulated VS-087 pair is the arm driver (`SimDualArm` behind `flatcell.control.DualArm`),
and the simulated top camera streams its renders into an image sequence as simulated time
passes, which the real cell's `OpenCVCamera` reads like any other source. Nothing of the
simulator reaches the real cell but frames and the arm protocol: the real cell's calibration
must come from `flatcell calibrate`, its flat area from its settings.

Try the real cell without hardware: ``FLATCELL_CELL=real FLATCELL_REAL_ARMS=sim.twin:arms
FLATCELL_REAL_CAMERA=<data>/twin/frames/%06d.png`` (see the README).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np

from flatcell.config import Settings
from sim.cell import SimCell
from sim.dual_arm import SimDualArm


class StreamingArms(SimDualArm):
    """The simulated arms, whose ticks also run the simulated camera at ``fps`` (sim time)."""

    def __init__(self, cell: SimCell, frames: Path, fps: float) -> None:
        super().__init__(cell, grip_vertices=cell.op.grip_vertices)
        cell.arms = self  # the cell's own operations drive these arms too
        cell.controller.arms = self
        self.frames = frames
        self.period_s = 1.0 / fps
        self.count = 0
        self._last_t = -np.inf

    def tick(self, n: int = 1) -> None:
        super().tick(n)
        if self.cell.data.time - self._last_t >= self.period_s:
            self.shoot()

    def close(self) -> None:
        """The driver's close: the twin's renderer goes with it."""
        _TWINS.pop(self.frames.parent, None)
        self.cell.close()

    def shoot(self) -> None:
        """One frame of the top camera, written whole (a reader never sees half a PNG)."""
        self.frames.mkdir(parents=True, exist_ok=True)
        path = self.frames / f"{self.count:06d}.png"
        tmp = path.with_name(f".{path.name}")
        cv2.imwrite(str(tmp) + ".png", cv2.cvtColor(self.cell.render(), cv2.COLOR_RGB2BGR))
        Path(str(tmp) + ".png").replace(path)
        self.count += 1
        self._last_t = float(self.cell.data.time)


class SimTwin:
    """A SimCell whose arms and camera a RealCell drives. ``start`` lays a seeded cloth down
    (the operator's job on a real table) and writes the first frames."""

    def __init__(self, folder: Path, fabric: str = "I", *, fps: float = 20.0,
                 library: Path | None = None) -> None:
        shutil.rmtree(folder / "frames", ignore_errors=True)  # a camera starts a new sequence
        self.cell = SimCell(fabric, library=library)
        self.arms = StreamingArms(self.cell, folder / "frames", fps)

    @property
    def camera_source(self) -> str:
        return str(self.arms.frames / "%06d.png")

    def start(self, seed: int, fabric: str = "I", tier: str = "buckles") -> None:
        self.cell.reset(seed, fabric, tier)
        self.arms.shoot()  # two frames: OpenCV reads a one-file sequence as a still image
        self.arms.shoot()

    def close(self) -> None:
        self.cell.close()


_TWINS: dict[Path, SimTwin] = {}


def arms(settings: Settings) -> StreamingArms:
    """The FLATCELL_REAL_ARMS factory: one twin per data dir, started on seed 0 if new."""
    folder = settings.data_dir / "twin"
    if folder not in _TWINS:
        twin = _TWINS[folder] = SimTwin(folder)
        twin.start(0)
    return _TWINS[folder].arms
