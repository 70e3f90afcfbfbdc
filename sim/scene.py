"""The cell as one MJCF model: black table, overhead frame, two VS-087 arms, two pads,
a top-down camera and the cloth (a 350 mm flexcomp of one of the paper's fabric types).

Settings follow the measured reference notes: discrete integrator, CG at 100 iterations and
tolerance 1e-6, stiff contacts, 2 mm vertex radius, self-collision, a plane for the table (a
box table doubles the cloth's contact count), dt 4 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatcell.config import default
from sim.appearance import FABRIC_TEX_PX, TABLE_TEX_PX
from sim.arms import ARMS, arm_mocap_bodies
from sim.fabrics import CLOTH_SIDE_M, Fabric
from sim.shapes import SPACING_M, piece

STIFF = 'solref="0.004 1" solimp="0.9999 0.9999 0.001"'
# The pad is soft resin (Elastic 50A): a softer contact than the table's, which also keeps the
# measured forces from chattering while the pad presses the light cloth vertices.
SOFT_PAD = 'solref="0.02 1" solimp="0.9 0.95 0.002"'
CAMERA_HEIGHT_M = 1.2
CAMERA_FOVY_DEG = 32.5  # the flat cloth spans ~128 px of a 256-px image
PAD_RADIUS_M = 0.015
PAD_HALF_HEIGHT_M = 0.005
GROUP_CLOTH, GROUP_PADS, GROUP_ROBOT = 0, 1, 2


@dataclass(frozen=True)
class SceneConfig:
    grid: int = 15
    timestep: float = 0.004
    iterations: int = 100
    tolerance: float = 1e-6
    cloth_damping: float = 0.1
    image_size: int = default("image_size")  # the working resolution of every image
    selfcollide: str = "auto"


def cloth_flexcomp(fabric: Fabric, config: SceneConfig, shape: str) -> tuple[str, int]:
    """The flexcomp's shape attributes (sim/shapes.py) and its vertex count. The square is
    the paper's grid of ``config.grid``² vertices; the rectangle a grid at the same spacing;
    other pieces are given point by point (a ``direct`` flexcomp)."""
    if shape == "square":
        n = config.grid
        spacing = CLOTH_SIDE_M / (n - 1)
        return (f'type="grid" dim="2" count="{n} {n} 1" '
                f'spacing="{spacing} {spacing} {spacing}" mass="{fabric.mass_kg}"'), n * n
    cut = piece(shape)
    mass = fabric.area_density_kg_m2 * cut.area_m2
    if cut.grid is not None:
        nx, ny = cut.grid
        return (f'type="grid" dim="2" count="{nx} {ny} 1" '
                f'spacing="{SPACING_M} {SPACING_M} {SPACING_M}" mass="{mass}"'), nx * ny
    fmt = lambda a: " ".join(f"{v:.6g}" for v in np.ravel(a))  # noqa: E731
    xyz = np.column_stack([cut.points, np.zeros(cut.nvert)])
    assert cut.triangles is not None
    return (f'type="direct" dim="2" point="{fmt(xyz)}" element="{fmt(cut.triangles)}" '
            f'texcoord="{fmt(cut.texcoords())}" mass="{mass}"'), cut.nvert


def build_mjcf(fabric: Fabric, config: SceneConfig = SceneConfig(), *, assets: str = "",
               props: str = "", textured: bool = False, shape: str = "square") -> str:
    """The cell's MJCF. `assets` and `props` (extra <asset> children and worldbody geoms, e.g.
    a calibration board, sim/charuco.py) are empty by default: the cell's scene is unchanged.
    ``textured``: the table and the cloth take their colour from textures that an appearance
    fills (sim/appearance.py); without it the scene is the paper's, colours in the geoms.
    ``shape``: the cut piece (sim/shapes.py); the square is the paper's."""
    cloth_shape, nvert = cloth_flexcomp(fabric, config, shape)
    size = config.image_size
    pads = "".join(
        f'<body name="{side}_pad" mocap="true" pos="{x} 0 0.3">'
        f'<geom name="{side}_pad" type="cylinder" size="{PAD_RADIUS_M} {PAD_HALF_HEIGHT_M}" '
        f'pos="0 0 {PAD_HALF_HEIGHT_M}" rgba="{rgba}" group="{GROUP_PADS}" '
        f'friction="1.2 0.005 0.0001" '
        f'{SOFT_PAD}/></body>'
        for side, x, rgba in (("left", -0.3, "0.1 0.75 0.1 1"), ("right", 0.3, "0.85 0.1 0.1 1"))
    )
    grips = "".join(
        f'<connect name="grip_{side}_{i}" body1="{side}_pad" body2="cloth_{i}" anchor="0 0 0" '
        f'active="false" {STIFF}/>'
        for side in ARMS for i in range(nvert)
    )
    frame = "".join(
        f'<geom type="box" size="{sx} {sy} {sz}" pos="{px} {py} {pz}" rgba="0.35 0.35 0.38 1" '
        f'contype="0" conaffinity="0" group="{GROUP_ROBOT}"/>'
        for sx, sy, sz, px, py, pz in (
            (0.85, 0.04, 0.04, 0, 0, 1.03),  # the beam the arms hang from
            (0.04, 0.04, 0.55, -0.85, 0, 0.52), (0.04, 0.04, 0.55, 0.85, 0, 0.52),
        )
    )
    table_look, cloth_look = 'rgba="0.015 0.015 0.015 1"', 'rgba="0.93 0.93 0.91 1"'
    if textured:
        assets += (
            f'<texture name="table_tex" type="2d" builtin="flat" rgb1="0 0 0" '
            f'width="{TABLE_TEX_PX}" height="{TABLE_TEX_PX}"/>'
            f'<material name="table_mat" texture="table_tex" texrepeat="1 1"/>'
            f'<texture name="cloth_tex" type="2d" builtin="flat" rgb1="1 1 1" '
            f'width="{FABRIC_TEX_PX}" height="{FABRIC_TEX_PX}"/>'
            f'<material name="cloth_mat" texture="cloth_tex"/>')
        table_look, cloth_look = 'rgba="1 1 1 1" material="table_mat"', \
            'rgba="1 1 1 1" material="cloth_mat"'
    return f"""
<mujoco model="flatcell_cell_{fabric.code}">
  <compiler angle="radian"/>
  <option timestep="{config.timestep}" integrator="discrete" solver="CG"
          iterations="{config.iterations}" tolerance="{config.tolerance}" cone="elliptic"/>
  <visual>
    <headlight ambient="0.32 0.32 0.32" diffuse="0.22 0.22 0.22" specular="0 0 0"/>
    <global offwidth="{max(640, size)}" offheight="{max(480, size)}"/>
  </visual>{f"<asset>{assets}</asset>" if assets else ""}
  <worldbody>
    <light name="key" pos="0.9 -0.7 1.3" dir="-0.6 0.45 -0.66" directional="true"
           diffuse="0.5 0.5 0.5" specular="0.03 0.03 0.03" castshadow="false"/>
    <geom name="table" type="plane" size="0.6 0.45 0.01" {table_look}
          friction="0.8 0.005 0.0001" {STIFF}/>
    <camera name="top" pos="0 0 {CAMERA_HEIGHT_M}" xyaxes="1 0 0 0 1 0" fovy="{CAMERA_FOVY_DEG}"/>
    <camera name="overview" pos="0 -1.45 1.25" xyaxes="1 0 0 0 0.6 0.8" fovy="50"/>
    {frame}
    {"".join(arm_mocap_bodies(side, group=GROUP_ROBOT) for side in ARMS)}
    {pads}{props}
    <flexcomp name="cloth" {cloth_shape} radius="0.002" pos="0 0 0.003" {cloth_look}
              group="{GROUP_CLOTH}">
      <contact selfcollide="{config.selfcollide}" condim="3" friction="0.9 0.005 0.0001" {STIFF}/>
      <elasticity young="{fabric.sim_young_pa}" poisson="0.3" thickness="{fabric.sim_thickness_m}"
                  elastic2d="both" damping="{config.cloth_damping}"/>
    </flexcomp>
  </worldbody>
  <equality>{grips}</equality>
</mujoco>
"""
