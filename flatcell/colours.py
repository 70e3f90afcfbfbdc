"""The colours of a decision wherever it is drawn (the paper's: left green, right red): the
network's point maps, the 3-D viewer, and the browser pages through GET /api/config."""

from __future__ import annotations

RGB = tuple[int, int, int]

LEFT_RGB: RGB = (0, 200, 0)
RIGHT_RGB: RGB = (220, 0, 0)
# Candidates: lighter, so the chosen points stand out among them.
LEFT_CANDIDATE_RGB: RGB = (120, 230, 120)
RIGHT_CANDIDATE_RGB: RGB = (240, 130, 130)
PAIR_LINE_RGB: RGB = (255, 212, 0)  # the line between the two chosen points
