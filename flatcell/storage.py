"""Every artefact a deployment stores, in one place.

Files under the data dir (shared by the API and the workers of a deployment): uploaded
originals and working images, step images (all content-addressed), replays, checkpoints and
the simulator's library of settled starts. Step snapshots (what a takeover resumes from) live in
the database instead (``Step.state``), so a worker with another data dir can take a trial over.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import IO

from flatcell.images import atomic_write


class Store:
    def __init__(self, data_dir: Path) -> None:
        self.root = data_dir
        self.images = data_dir / "images"
        self.originals = data_dir / "originals"
        self.steps = data_dir / "steps"

    def path(self, rel: str | Path) -> Path:
        """A stored artefact from the relative path a row holds."""
        return self.root / rel

    def image_path(self, sha256: str) -> Path:
        return self.images / sha256[:2] / f"{sha256}.png"

    def step_path(self, sha256: str) -> Path:
        return self.steps / sha256[:2] / f"{sha256}.png"

    def put_step_png(self, png: bytes) -> str:
        """A trial step's before/after image, by content hash; returns the hash."""
        sha = hashlib.sha256(png).hexdigest()
        atomic_write(self.step_path(sha), png)
        return sha

    def original_path(self, sha256: str, ext: str) -> Path:
        return self.originals / sha256[:2] / f"{sha256}.{ext}"

    def put(self, sha256: str, original: bytes | IO[bytes], ext: str,
            working_png: bytes) -> list[Path]:
        """Store an upload's original and working image; returns the files this call created
        (not those already there: content-addressed, they may belong to other rows), so that
        a caller whose batch fails can remove exactly what it added."""
        created: list[Path] = []
        try:
            for path, data in ((self.original_path(sha256, ext), original),
                               (self.image_path(sha256), working_png)):
                if atomic_write(path, data):
                    created.append(path)
        except BaseException:
            self.remove(created)
            raise
        return created

    @staticmethod
    def remove(paths: list[Path]) -> None:
        for path in paths:
            path.unlink(missing_ok=True)

    @staticmethod
    def replay_rel(trial_id: int, index: int) -> str:
        return f"replays/trial{trial_id}/step{index}.npz"

    @staticmethod
    def checkpoint_rel(name: str, version: int) -> str:
        return f"checkpoints/{name}-v{version}.pt"

    @property
    def background_model(self) -> Path:
        """The empty table as the real cell's camera sees it (`flatcell perception
        background`): perception segments against it (flatcell/vision/background.py)."""
        return self.root / "perception" / "background.npz"

    @property
    def flat_area(self) -> Path:
        """The flat fabric's area as measured (`flatcell perception flat-area`): coverage's
        denominator on the real cell, over FLATCELL_FULL_AREA_PX."""
        return self.root / "perception" / "flat-area.json"

    @property
    def sim_library(self) -> Path:
        """Settled simulator starts, filled as seeds are used (sim/library.py)."""
        return self.root / "sim-states" / "library"
