"""A folder of settled initial states, filled as seeds are used: a reset loads the state
instead of regenerating it (the seed still decides which, and the two are bit-identical)."""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict
from pathlib import Path

import mujoco
import numpy as np

from sim.fabrics import Fabric
from sim.scene import SceneConfig
from sim.states import STATES_VERSION


def library_key(fabric: Fabric, tier: str, scene: SceneConfig, shape: str = "square") -> str:
    """Everything that changes a settled state: the start generator's version, the fabric's
    parameters, the tier, the scene's model settings and the MuJoCo that settled it (another
    MuJoCo may settle the same start elsewhere). The digest covers every field, so a changed
    parameter is a new folder, not a stale state under the old name."""
    digest = hashlib.sha256(repr((sorted(asdict(fabric).items()),
                                  sorted(asdict(scene).items()))).encode()).hexdigest()[:12]
    piece = "" if shape == "square" else f"-{shape}"  # the square's folders keep their names
    return f"{STATES_VERSION}-{fabric.code}-{tier}{piece}-mj{mujoco.__version__}-{digest}"


def library_path(root: Path, fabric: Fabric, tier: str, seed: int, scene: SceneConfig,
                 shape: str = "square") -> Path:
    return root / library_key(fabric, tier, scene, shape) / f"{seed}.npz"


def load(path: Path) -> np.ndarray | None:
    return np.load(path)["state"] if path.exists() else None


def link(library: Path, shared: Path) -> None:
    """Make a data dir's library folder (``Store.sim_library``) a link to ``shared``, a library
    kept across data dirs (the labeller bench's cache, the test run's one library), unless the
    folder exists already. Settled states depend only on the key, so any data dir may share."""
    if library.exists() or library.is_symlink():
        return
    shared.mkdir(parents=True, exist_ok=True)
    library.parent.mkdir(parents=True, exist_ok=True)
    library.symlink_to(shared, target_is_directory=True)


def store(path: Path, state: np.ndarray) -> None:
    """Written whole or not at all: several workers (processes) may fill the same library."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.{id(state)}.tmp.npz")
    np.savez(tmp, state=state)
    tmp.replace(path)
