"""A folder of settled initial states, filled as seeds are used: a reset loads the state
instead of regenerating it (the seed still decides which, and the two are bit-identical)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.scene import SceneConfig
from sim.states import STATES_VERSION


def library_path(root: Path, fabric: str, tier: str, seed: int, scene: SceneConfig) -> Path:
    """Keyed by everything that changes the settled state: generator, fabric, tier, model."""
    key = f"{STATES_VERSION}-{fabric}-{tier}-g{scene.grid}-dt{scene.timestep}-it{scene.iterations}"
    return root / key / f"{seed}.npz"


def load(path: Path) -> np.ndarray | None:
    return np.load(path)["state"] if path.exists() else None


def store(path: Path, state: np.ndarray) -> None:
    """Written whole or not at all: several workers may fill the same library."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{id(state)}.tmp.npz")
    np.savez(tmp, state=state)
    tmp.replace(path)
