"""The ``crumpled`` tier's start, made the way a person crumples a cloth: with the hands.

Overlapping buckles and a lasting fold cannot be laid down as a shape (the reference notes:
overlapping arches blow up, a corner mirrored over springs back open while settling), so the
cell makes them. From a settled ``buckles`` start:

1. **Push**: both pads grip the cloth 16–22 cm apart on a line through its middle, drawn at any
   angle (so it crosses the buckles), lift 1.5 cm and close in by 7–11 cm, put it down and let
   go: a new ridge across the old ones.
2. **Fold**: one pad grips the cloth's farthest point along a diagonal, lifts it 5 cm, carries it
   back over the cloth by 10–16 cm, lays it 1 cm above and lets go: a flap lying on the cloth.

The pads are moved as the mocap bodies they are (no IK: this is the person, not the arms), at
0.25 m/s, with physics on throughout; then the cloth settles. Everything is drawn from the
trial's generator, so the seed decides the start.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from sim.dual_arm import HOME

if TYPE_CHECKING:
    from sim.cell import SimCell

SPEED_M_S = 0.25


def _move(cell: SimCell, targets: dict[str, np.ndarray]) -> None:
    """Carry the named pads in straight lines to ``targets`` with the physics running."""
    idx, d = cell.index, cell.data
    start = {s: d.mocap_pos[idx.mocap[f"{s}_pad"]].copy() for s in targets}
    dist = max(float(np.linalg.norm(targets[s] - start[s])) for s in targets)
    n = max(1, int(dist / (SPEED_M_S * cell.model.opt.timestep)))
    for k in range(1, n + 1):
        for s, goal in targets.items():
            d.mocap_pos[idx.mocap[f"{s}_pad"]] = start[s] + (goal - start[s]) * k / n
        cell.step()


def _place(cell: SimCell, side: str, point: np.ndarray) -> None:
    cell.data.mocap_pos[cell.index.mocap[f"{side}_pad"]] = point
    mujoco.mj_forward(cell.model, cell.data)


def _surface(cell: SimCell, xy: np.ndarray) -> np.ndarray:
    return np.array([*xy, cell.arms.surface_height(xy)])


def push(cell: SimCell, rng: np.random.Generator) -> None:
    cloth = cell.cloth()
    middle = cloth[:, :2].mean(0) + rng.uniform(-0.03, 0.03, size=2)
    angle = rng.uniform(0.0, np.pi)
    u = np.array([np.cos(angle), np.sin(angle)])
    half = 0.5 * rng.uniform(0.16, 0.22)
    close = 0.5 * rng.uniform(0.07, 0.11)
    ends = {"left": middle - half * u, "right": middle + half * u}
    for side, xy in ends.items():
        _place(cell, side, _surface(cell, xy))
        cell.arms.grip(side)
    lift = np.array([0.0, 0.0, 0.015])
    _move(cell, {s: cell.arms.tool_position(s) + lift for s in ends})
    toward = {"left": close * u, "right": -close * u}
    _move(cell, {s: cell.arms.tool_position(s) + np.array([*toward[s], 0.0]) for s in ends})
    _move(cell, {s: cell.arms.tool_position(s) - lift for s in ends})
    for side in ends:
        cell.arms.release(side)
    _move(cell, {s: cell.arms.tool_position(s) + np.array([0.0, 0.0, 0.04]) for s in ends})


def fold(cell: SimCell, rng: np.random.Generator) -> None:
    cloth = cell.cloth()
    diag = np.array([(-1, -1), (1, -1), (1, 1), (-1, 1)][int(rng.integers(4))]) / np.sqrt(2)
    centre = cloth[:, :2].mean(0)
    tip = cloth[int(np.argmax((cloth[:, :2] - centre) @ diag)), :2]
    side = "left" if diag[0] < 0 else "right"
    _place(cell, side, _surface(cell, tip))
    cell.arms.grip(side)
    up = cell.arms.tool_position(side) + np.array([0.0, 0.0, 0.05])
    _move(cell, {side: up})
    back = rng.uniform(0.10, 0.16)
    over = up - np.array([*(back * diag), 0.0])
    _move(cell, {side: over})
    rest = _surface(cell, over[:2]) + np.array([0.0, 0.0, 0.01])
    _move(cell, {side: rest})
    cell.arms.release(side)
    _move(cell, {side: cell.arms.tool_position(side) + np.array([0.0, 0.0, 0.05])})


def crumple(cell: SimCell, rng: np.random.Generator) -> None:
    """Push, then fold (the cell's physics runs; CellUnstable propagates to the generator)."""
    push(cell, rng)
    cell.settle(0.2, 0.6)
    fold(cell, rng)
    for side in HOME:
        _place(cell, side, HOME[side])
