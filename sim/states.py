"""Seeded deformed fabrics in the paper's regime, built directly as shapes, then settled.

Tier ``buckles`` (the default, after the reference notes' generator): one or two parallel arches
(buckles) along an axis drawn from ±90°, 8–14 cm total compression, arch chords 3–6 cm, band
centres within ±12 cm of the compressed cloth's middle, each band's compression tapering by up
to ±50% along its ridge, arc length preserved, bands never overlapping; then a rotation of ±30°
and a shift of ±3 cm. Tier ``corner`` adds a folded corner on top: the vertices past a chord
near one corner are mirrored over it and laid on the cloth a vertex diameter above. Tier
``crumpled`` (beyond the paper) is made by the cell: the buckles, then a push across them and a
corner folded over by the pads (sim/crumple.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TIERS = ("buckles", "corner", "crumpled")
# A start's coverage must lie in its tier's window, else the generator draws again.
COVERAGE_WINDOW = {"buckles": (0.60, 0.92), "corner": (0.60, 0.92), "crumpled": (0.40, 0.85)}
# bump when the generator changes: stored state libraries are keyed by it (s2: every start in
# the camera's view)
STATES_VERSION = "s2"
# Every start lies this far inside the top camera's picture: the largest calibration error an
# appearance set draws (3 px) and the confidence check's border, so no picture of a start
# shows the cloth leaving the view (s1 made seed 5044's corner start touching the right edge).
IN_VIEW_MARGIN_PX = 4
VERTEX_RADIUS_M = 0.002
HALF_SIDE_M = 0.175


@dataclass(frozen=True)
class Band:
    centre: float  # where the chord's middle lies, along the axis, on the compressed cloth (m)
    chord: float  # m
    compression: float  # arc length − chord at the middle of the ridge (m)
    taper: float  # relative change of compression from the ridge's middle to its ends


def arch_profile(chord: float, arc: float,
                 n: int = 120) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sin² bump over ``chord`` whose length is ``arc``: samples (ξ, z, length so far)."""
    xi = np.linspace(0.0, chord, n)
    shape = np.sin(np.pi * xi / chord) ** 2
    lo, hi = 0.0, arc
    for _ in range(40):  # bisection on the height
        h = 0.5 * (lo + hi)
        length = np.hypot(np.diff(xi), h * np.diff(shape)).sum()
        lo, hi = (h, hi) if length < arc else (lo, h)
    z = 0.5 * (lo + hi) * shape
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xi), np.diff(z)))])
    return xi, z, s


def buckle(s0: float, bands: list[Band], ridge: float) -> tuple[float, float]:
    """Material coordinate s0 along the axis → (deformed coordinate, height).

    ``ridge`` ∈ [−1, 1] is where the point lies along the ridges, for the taper.
    """
    comps = [b.compression * (1.0 + b.taper * ridge) for b in bands]
    total = sum(comps)
    before = 0.0  # compression taken up by the bands already passed
    for b, c in zip(bands, comps, strict=True):
        start_def = b.centre - 0.5 * b.chord - 0.5 * total  # on the uncentred compressed cloth
        start_mat = start_def + before
        if s0 < start_mat:
            break
        if s0 <= start_mat + b.chord + c:
            xi, z, s = arch_profile(b.chord, b.chord + c)
            sigma = s0 - start_mat
            return (start_def + float(np.interp(sigma, s, xi)) + 0.5 * total,
                    float(np.interp(sigma, s, z)))
        before += c
    return s0 - before + 0.5 * total, 0.0


def _fits(bands: list[Band], half: float = HALF_SIDE_M) -> bool:
    """Every band's arc lies inside the cloth (``half`` either side of its middle) at both
    taper extremes, with bands apart."""
    for ridge in (-1.0, 1.0):
        comps = [b.compression * (1.0 + b.taper * ridge) for b in bands]
        total, before = sum(comps), 0.0
        for b, c in zip(bands, comps, strict=True):
            start = b.centre - 0.5 * b.chord - 0.5 * total + before
            if start < -half + 0.02 or start + b.chord + c > half - 0.02:
                return False
            before += c
    return len(bands) == 1 or (bands[1].centre - bands[0].centre
                               > 0.5 * (bands[0].chord + bands[1].chord) + 0.02)


def sample_bands(rng: np.random.Generator, half: float = HALF_SIDE_M) -> list[Band]:
    """One or two non-overlapping bands sharing 8–14 cm of compression."""
    count = int(rng.integers(1, 3))
    total = rng.uniform(0.08, 0.14)
    share = rng.uniform(0.35, 0.65)
    shares = [1.0] if count == 1 else [share, 1.0 - share]
    for _ in range(200):
        bands = [Band(centre=float(c), chord=float(rng.uniform(0.03, 0.06)),
                      compression=float(total * sh), taper=float(rng.uniform(-0.5, 0.5)))
                 for c, sh in zip(np.sort(rng.uniform(-0.12, 0.12, size=count)), shares,
                                  strict=True)]
        if _fits(bands, half):
            return bands
    return [Band(centre=0.0, chord=0.045, compression=total, taper=0.0)]


def deformed_grid(rest_xy: np.ndarray, rng: np.random.Generator, tier: str,
                  half_extent: float = HALF_SIDE_M) -> np.ndarray:
    """(N, 2) rest positions of the piece → (N, 3) deformed positions above the table.
    ``half_extent``: how far bands may reach from the middle (sim/shapes.py's
    ``Piece.half_extent_m``; the square's half side). Tier ``crumpled`` starts as ``buckles``
    here; the cell then pushes and folds it (sim/crumple.py)."""
    if tier not in TIERS:
        raise ValueError(f"unknown tier {tier!r}; choose from {TIERS}")
    axis = rng.uniform(-np.pi / 2, np.pi / 2)
    c, s = np.cos(axis), np.sin(axis)
    rot = np.array([[c, -s], [s, c]])
    local = rest_xy @ rot  # column 0 along the axis, column 1 along the ridges
    bands = sample_bands(rng, half_extent)
    half_ridge = np.abs(local[:, 1]).max()
    mapped = np.array([buckle(float(a), bands, float(t / half_ridge)) for a, t in local])
    xy = np.column_stack([mapped[:, 0], local[:, 1]]) @ rot.T
    z = mapped[:, 1]
    if tier == "corner":
        xy, z = fold_corner(xy, z, rest_xy, rng)
    theta = rng.uniform(-np.pi / 6, np.pi / 6)
    c, s = np.cos(theta), np.sin(theta)
    xy = xy @ np.array([[c, -s], [s, c]]).T + rng.uniform(-0.03, 0.03, size=2)
    return np.column_stack([xy, VERTEX_RADIUS_M + z])


def fold_corner(xy: np.ndarray, z: np.ndarray, rest_xy: np.ndarray,
                rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fold one corner over along a chord 6–10 cm from it, onto the top of the cloth (a
    piece's "corner": its farthest point along one of the four diagonals)."""
    sx, sy = ((-1, -1), (1, -1), (1, 1), (-1, 1))[int(rng.integers(4))]
    normal_rest = np.array([sx, sy]) / np.sqrt(2)
    depth = rng.uniform(0.06, 0.10)
    along = rest_xy @ normal_rest
    chord = float(along.max()) - depth / np.sqrt(2)
    flap = along > chord
    if not flap.any():
        return xy, z
    # The fold line in the deformed cloth: through the flap's hinge vertices, normal to it.
    hinge = (along > chord - 0.03) & ~flap
    normal = normal_rest
    line = float((xy[hinge] @ normal).mean()) if hinge.any() else float((xy @ normal).max())
    out_xy = xy.copy()
    dist = xy[flap] @ normal - line
    out_xy[flap] = xy[flap] - 2.0 * dist[:, None] * normal
    out_z = z.copy()
    out_z[flap] = z[flap] + 2.2 * VERTEX_RADIUS_M
    return out_xy, out_z
