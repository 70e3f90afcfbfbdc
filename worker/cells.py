"""The cells a worker can run, and their 3-D viewers, by name (``Settings.cell``).

Imported only when asked for: a worker of the simulated cell never loads a camera driver,
and the core never imports either.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from flatcell.cell import Cell, Viewer
from flatcell.config import Settings
from flatcell.storage import Store


def _sim(settings: Settings) -> Cell:
    from sim.cell import SimCell

    return SimCell(library=Store(settings.data_dir).sim_library)


def _real(settings: Settings) -> Cell:
    from real.cell import real_cell

    return real_cell(settings)


CELLS: dict[str, Callable[[Settings], Cell]] = {"sim": _sim, "real": _real}
VIEWERS = {"sim": "sim.viewer:CellViewer"}


def make_cell(settings: Settings) -> Cell:
    try:
        return CELLS[settings.cell](settings)
    except KeyError:
        raise ValueError(f"unknown cell {settings.cell!r}; choose from {sorted(CELLS)}") from None


def make_viewer(kind: str, **kwargs: Any) -> Viewer | None:
    """The 3-D viewer for a kind of cell (host, port, fps), or None if that kind has none."""
    if kind not in VIEWERS:
        return None
    module, _, cls = VIEWERS[kind].partition(":")
    return getattr(importlib.import_module(module), cls)(**kwargs)
