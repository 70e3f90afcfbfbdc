from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from sim.cell import SimCell


@pytest.fixture(scope="module")
def cell() -> Iterator[SimCell]:
    c = SimCell("I")
    yield c
    c.close()
