"""The named appearance sets a simulated cell renders with (sim/appearance.py draws them):
their names, which are held out from training, and the check training jobs make."""

from __future__ import annotations

from typing import Literal, get_args

AppearanceSet = Literal["clean", "varied", "wood-floor", "green-markers", "studio"]
APPEARANCE_SETS: tuple[str, ...] = get_args(AppearanceSet)
CLEAN = "clean"  # the paper's picture: white cloth on a black table
TRAINING = "varied"  # every factor drawn broadly: what training jobs render
HELD_OUT: tuple[str, ...] = ("wood-floor", "green-markers", "studio")  # never trained on


def check_trainable(name: str) -> str:
    """A training job's appearance set: any but a held-out one."""
    if name in HELD_OUT:
        raise ValueError(f"appearance set {name!r} is held out: no job that makes training data "
                         f"may render it (held out: {', '.join(HELD_OUT)})")
    return name
