"""Triangle meshes of MuJoCo's primitive geoms, for drawing the cell outside MuJoCo (viser).

Every mesh is in the geom's own frame (MuJoCo's convention: cylinders and capsules along z).
"""

from __future__ import annotations

import mujoco
import numpy as np

Mesh = tuple[np.ndarray, np.ndarray]  # (V, 3) float32 vertices, (F, 3) uint32 faces


PLANE_HALF_THICKNESS_M = 0.001


def box(half: np.ndarray) -> Mesh:
    hx, hy, hz = (float(v) for v in half)
    v = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return v, np.array(f, np.uint32)


def lathe(profile: list[tuple[float, float]], segments: int = 20) -> Mesh:
    """Revolve a (radius, z) profile, bottom to top, about z; zero radii close the ends."""
    ang = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    rings = [np.stack([r * np.cos(ang), r * np.sin(ang), np.full(segments, z)], axis=1)
             for r, z in profile]
    v = np.concatenate(rings).astype(np.float32)
    faces = []
    for i in range(len(profile) - 1):
        a, b = i * segments, (i + 1) * segments
        for j in range(segments):
            k = (j + 1) % segments
            faces += [(a + j, a + k, b + k), (a + j, b + k, b + j)]
    return v, np.array(faces, np.uint32)


def cylinder(radius: float, half_length: float, segments: int = 20) -> Mesh:
    h = half_length
    return lathe([(0.0, -h), (radius, -h), (radius, h), (0.0, h)], segments)


def capsule(radius: float, half_length: float, segments: int = 16, cap_rings: int = 4) -> Mesh:
    phis = np.linspace(-np.pi / 2, 0.0, cap_rings + 1)
    bottom = [(radius * np.cos(p), -half_length + radius * np.sin(p)) for p in phis]
    top = [(r, -z) for r, z in reversed(bottom)]
    return lathe(bottom + top, segments)


def geom_mesh(model: mujoco.MjModel, geom: int) -> Mesh | None:
    """The geom's mesh in its own frame, or None for types not drawn (meshes, heightfields)."""
    kind, size = int(model.geom_type[geom]), model.geom_size[geom]
    if kind == mujoco.mjtGeom.mjGEOM_PLANE:  # a thin slab whose top face is the plane
        v, f = box(np.array([size[0], size[1], PLANE_HALF_THICKNESS_M]))
        v[:, 2] -= PLANE_HALF_THICKNESS_M
        return v, f
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return box(size)
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return cylinder(float(size[0]), float(size[1]))
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return capsule(float(size[0]), float(size[1]))
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return capsule(float(size[0]), 0.0)
    return None


def transformed(mesh: Mesh, pos: np.ndarray, quat_wxyz: np.ndarray) -> Mesh:
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat_wxyz, float))
    v, f = mesh
    return (v @ rot.reshape(3, 3).T + pos).astype(np.float32), f


def merged(meshes: list[Mesh]) -> Mesh:
    verts, faces, offset = [], [], 0
    for v, f in meshes:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(verts), np.concatenate(faces).astype(np.uint32)
