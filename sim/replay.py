"""What the 3D view shows of the cell at one instant, and light per-step records of it.

A `Frame` is the cloth's vertices, both arms' joints, the pads and the internal force. The
live viewer draws the latest frame; a `ReplayRecorder` keeps frames at a few per simulated
second (and one at every phase change, so the pads' moves in the air are in it) and saves them
beside the step as one compressed .npz of ~30–60 kB, which any viewer can play back later.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flatcell.cell import Recording
from sim.arms import ARMS

REPLAY_VERSION = 1


@dataclass(frozen=True)
class Frame:
    t: float  # simulated time (s)
    cloth: np.ndarray  # (N, 3) vertex positions (m)
    q: dict[str, np.ndarray]  # joint angles per arm (rad)
    pads: np.ndarray  # (2, 3) pad contact faces, left then right (m)
    force_n: float  # internal force while pulling, else 0
    phase: str

    @classmethod
    def from_cell(cls, cell: Any) -> Frame:
        return cls(t=float(cell.data.time), cloth=cell.cloth().astype(np.float32),
                   q={s: np.array(cell.q[s], dtype=np.float32) for s in ARMS},
                   pads=np.array([cell.pad_position(s) for s in ARMS], np.float32),
                   force_n=float(cell.f_int), phase=str(cell.phase))


def interpolate(a: Frame, b: Frame, w: float) -> Frame:
    """A frame a fraction w of the way from a to b (linear in vertices and joints)."""
    mix = lambda x, y: ((1 - w) * x + w * y).astype(np.float32)  # noqa: E731
    return Frame(t=(1 - w) * a.t + w * b.t, cloth=mix(a.cloth, b.cloth),
                 q={s: mix(a.q[s], b.q[s]) for s in ARMS}, pads=mix(a.pads, b.pads),
                 force_n=(1 - w) * a.force_n + w * b.force_n, phase=b.phase if w > 0.5 else a.phase)


class ReplayRecorder(Recording):
    """Collects frames from the cell's frame hook: every 1/fps simulated seconds and at each
    phase change. Cheap enough to stay on for every step (one copy of the vertices)."""

    def __init__(self, fps: float = 10.0) -> None:
        self.period = 1.0 / fps
        self.frames: list[Frame] = []
        self._last_t = -np.inf
        self._last_phase: str | None = None

    def on_frame(self, cell: Any) -> None:
        t, phase = float(cell.data.time), str(cell.phase)
        if t - self._last_t >= self.period or phase != self._last_phase:
            self.capture(cell)

    def capture(self, cell: Any) -> None:
        frame = Frame.from_cell(cell)
        self.frames.append(frame)
        self._last_t, self._last_phase = frame.t, frame.phase

    @property
    def usable(self) -> bool:
        return bool(self.frames) and all(np.isfinite(f.cloth).all() for f in self.frames)

    def save(self, path: Path, **meta: Any) -> None:
        save_frames(path, self.frames, **meta)


def save_frames(path: Path, frames: list[Frame], **meta: Any) -> None:
    if not frames:
        raise ValueError("a replay needs at least one frame")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    qs: dict[str, Any] = {f"q_{s}": np.stack([f.q[s] for f in frames]) for s in ARMS}
    extra: dict[str, Any] = {k: np.asarray(v) for k, v in meta.items()}
    np.savez_compressed(
        tmp, version=REPLAY_VERSION, t=np.array([f.t for f in frames]),
        cloth=np.stack([f.cloth for f in frames]),
        **qs,
        pads=np.stack([f.pads for f in frames]),
        force=np.array([f.force_n for f in frames], np.float32),
        phase=np.array([f.phase for f in frames]),
        **extra)
    tmp.replace(path)


def load_frames(path: Path) -> list[Frame]:
    with np.load(path) as z:
        if int(z["version"]) != REPLAY_VERSION:
            raise ValueError(f"{path.name}: replay version {int(z['version'])}, "
                             f"this build reads {REPLAY_VERSION}")
        return [Frame(t=float(z["t"][i]), cloth=z["cloth"][i],
                      q={s: z[f"q_{s}"][i] for s in ARMS}, pads=z["pads"][i],
                      force_n=float(z["force"][i]), phase=str(z["phase"][i]))
                for i in range(len(z["t"]))]
