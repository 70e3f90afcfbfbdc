"""Cut pieces: the flat shape of the simulated cloth, as the flex's rest mesh.

The paper tests one piece, a 350 mm square (``square``, a 15×15 flexcomp grid, unchanged).
Beyond it, at the same vertex spacing (25 mm) so that the physics is the same cloth:

- ``rectangle``: 2:1, 500 × 250 mm (a 21×11 grid);
- ``circle``: 380 mm across;
- ``shirt-front``: the left front panel of a shirt as a pattern maker cuts it (straight centre
  front, neckline, shoulder slope, armhole, side seam, straight hem), 260 × 440 mm: not
  symmetric about any line, the case the paper names as its limit.

The circle and the panel are triangulated here (boundary points every spacing, grid points
inside, Delaunay, triangles outside the outline dropped) and given to MuJoCo as a ``direct``
flexcomp. Every piece is centred on its area's centroid. Each piece's flat area is measured by
the cell from its own flat render, so coverage is relative to the piece.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

SHAPES = ("square", "rectangle", "circle", "shirt-front")
SPACING_M = 0.025  # the square's 350 mm over 14 intervals
SQUARE_SIDE_M = 0.35


@dataclass(frozen=True)
class Piece:
    name: str
    points: np.ndarray  # (N, 2) rest positions on the table, m, centred
    triangles: np.ndarray | None  # (M, 3) for a direct flexcomp; None: a grid
    grid: tuple[int, int] | None  # a flexcomp grid's count (x, y); None: direct

    @property
    def area_m2(self) -> float:
        if self.triangles is None:
            assert self.grid is not None
            return (self.grid[0] - 1) * (self.grid[1] - 1) * SPACING_M**2
        return float(_triangle_areas(self.points, self.triangles).sum())

    @property
    def nvert(self) -> int:
        return len(self.points)

    @property
    def half_extent_m(self) -> float:
        """Half the piece's smallest width through its centre: how far a buckle's band may
        reach from the middle (the square's is its half side, as the paper's states had)."""
        if self.name == "square":
            return SQUARE_SIDE_M / 2
        widths = []
        for angle in np.linspace(0.0, np.pi, 12, endpoint=False):
            along = self.points @ np.array([np.cos(angle), np.sin(angle)])
            across = self.points @ np.array([-np.sin(angle), np.cos(angle)])
            near = np.abs(across) < SPACING_M
            widths.append(min(along[near].max(), -along[near].min()))
        return float(min(widths))

    def texcoords(self) -> np.ndarray:
        """(N, 2) texture coordinates: the piece's bounding square mapped to [0, 1]²."""
        lo, hi = self.points.min(0), self.points.max(0)
        side = float((hi - lo).max())
        return (self.points - lo) / side


def _triangle_areas(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    return 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                        - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def _grid_points(nx: int, ny: int) -> np.ndarray:
    """MuJoCo's flexcomp grid order (x slowest), centred: what SceneIndex.rest_xy reads."""
    xs = (np.arange(nx) - (nx - 1) / 2) * SPACING_M
    ys = (np.arange(ny) - (ny - 1) / 2) * SPACING_M
    return np.array([(x, y) for x in xs for y in ys])


def _resample(outline: np.ndarray, step: float) -> np.ndarray:
    """Points along a closed outline, about ``step`` apart, every corner kept."""
    out: list[np.ndarray] = []
    for a, b in zip(outline, np.roll(outline, -1, axis=0), strict=True):
        n = max(1, int(round(np.linalg.norm(b - a) / step)))
        out.extend(a + (b - a) * k / n for k in range(n))
    return np.array(out)


def _mesh_inside(outline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points every spacing, grid points more than half a spacing inside, Delaunay
    triangles whose centroid lies inside the outline; centred on the area's centroid."""
    boundary = _resample(outline, SPACING_M)
    contour = (outline * 1e4).astype(np.float32).reshape(-1, 1, 2)
    lo, hi = outline.min(0), outline.max(0)
    gx = np.arange(lo[0], hi[0] + SPACING_M, SPACING_M)
    gy = np.arange(lo[1], hi[1] + SPACING_M, SPACING_M)
    inner = [(x, y) for x in gx for y in gy
             if cv2.pointPolygonTest(contour, (float(x * 1e4), float(y * 1e4)), True)
             > 0.6 * SPACING_M * 1e4]
    points = np.concatenate([boundary, np.array(inner)])
    pad = 0.1
    subdiv = cv2.Subdiv2D((int((lo[0] - pad) * 1e4), int((lo[1] - pad) * 1e4),
                           int((hi[0] - lo[0] + 2 * pad) * 1e4),
                           int((hi[1] - lo[1] + 2 * pad) * 1e4)))
    for x, y in points:
        subdiv.insert((float(x * 1e4), float(y * 1e4)))
    index = {(round(x * 1e4, 1), round(y * 1e4, 1)): i for i, (x, y) in enumerate(points)}
    triangles = []
    for t in subdiv.getTriangleList():
        corners = [(round(float(t[k]), 1), round(float(t[k + 1]), 1)) for k in (0, 2, 4)]
        if not all(c in index for c in corners):
            continue  # a triangle on Subdiv2D's own outer vertices
        cx, cy = np.mean(corners, axis=0)
        if cv2.pointPolygonTest(contour, (float(cx), float(cy)), False) > 0:
            triangles.append([index[c] for c in corners])
    tri = np.array(triangles, dtype=np.int64)
    used = np.unique(tri)  # a point no kept triangle uses would float free
    remap = np.full(len(points), -1)
    remap[used] = np.arange(len(used))
    points, tri = points[used], remap[tri]
    # Counter-clockwise, as MuJoCo's grid's triangles are (their normals point up).
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    areas = _triangle_areas(points, tri)
    centroid = (areas[:, None] * points[tri].mean(1)).sum(0) / areas.sum()
    return points - centroid, tri


def _circle() -> np.ndarray:
    n = int(round(np.pi * 0.38 / SPACING_M))
    angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return 0.19 * np.column_stack([np.cos(angle), np.sin(angle)])


def _shirt_front() -> np.ndarray:
    """The left front panel's outline (m), counter-clockwise from the hem at centre front."""
    return np.array([
        (-0.13, -0.22), (0.13, -0.22),  # hem
        (0.13, 0.06),  # side seam up to the underarm
        (0.105, 0.075), (0.085, 0.10), (0.075, 0.135), (0.073, 0.175),  # armhole
        (0.078, 0.21),  # shoulder point
        (-0.045, 0.235),  # shoulder slope up to the neck
        (-0.06, 0.205), (-0.085, 0.175), (-0.11, 0.158), (-0.13, 0.152),  # neckline
    ])  # then down the straight centre front to the hem


@cache
def piece(name: str) -> Piece:
    if name == "square":
        return Piece(name, _grid_points(15, 15), None, (15, 15))
    if name == "rectangle":
        return Piece(name, _grid_points(21, 11), None, (21, 11))
    if name == "circle":
        return Piece(name, *_mesh_inside(_circle()), None)
    if name == "shirt-front":
        return Piece(name, *_mesh_inside(_shirt_front()), None)
    raise ValueError(f"unknown shape {name!r}; choose from {SHAPES}")
