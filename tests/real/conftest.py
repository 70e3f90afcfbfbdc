from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from real.rig import Rig
from tests.helpers import shared_sim_library


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    """The whole cell emulated on 127.0.0.1 in this process (real/rig.py), seed 5001 laid (from
    the run's state library once a test has settled it)."""
    r = Rig(tmp_path / "rig", library=shared_sim_library())
    r.start(5001)
    yield r
    r.close()
