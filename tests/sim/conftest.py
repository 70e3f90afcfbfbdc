from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from sim.cell import SimCell
from tests.helpers import shared_sim_library


@pytest.fixture(scope="module")
def cell() -> Iterator[SimCell]:
    c = SimCell("I", library=shared_sim_library())
    yield c
    c.close()
