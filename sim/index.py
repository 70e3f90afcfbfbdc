"""Where things are in the compiled scene: the cloth's vertices, the mocap bodies, the pads'
geoms and the grip constraints, looked up once per model."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.arms import ARMS, JOINTS


@dataclass(frozen=True)
class SceneIndex:
    nvert: int
    vert_body: np.ndarray  # body id of each cloth vertex
    vert_qadr: np.ndarray  # its slide joints' first qpos address
    vert_dadr: np.ndarray  # and first dof address
    vert_mass: np.ndarray
    rest_xy: np.ndarray  # (N, 2) the flat cloth
    elements: np.ndarray  # (M, 3) the flex's triangles
    mocap: dict[str, int]  # mocap id of each pad and arm link body
    pad_geom: dict[str, int]
    grip_eq: dict[str, np.ndarray]  # per side, the connect constraint of each vertex

    @classmethod
    def of(cls, m: mujoco.MjModel, flex: int = 0) -> SceneIndex:
        adr, n = int(m.flex_vertadr[flex]), int(m.flex_vertnum[flex])
        vert_body = m.flex_vertbodyid[adr:adr + n].copy()
        e0, ne = int(m.flex_elemdataadr[flex]), int(m.flex_elemnum[flex])
        bodies = ([f"{s}_pad" for s in ARMS] + [f"{s}_base_vis" for s in ARMS]
                  + [f"{s}_link{i + 1}_vis" for s in ARMS for i in range(len(JOINTS))])
        return cls(
            nvert=n, vert_body=vert_body,
            vert_qadr=np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in vert_body]),
            vert_dadr=np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in vert_body]),
            vert_mass=m.body_mass[vert_body].copy(),
            rest_xy=m.body_pos[vert_body][:, :2].copy(),
            elements=m.flex_elem[e0:e0 + 3 * ne].reshape(-1, 3),
            mocap={name: int(m.body_mocapid[m.body(name).id]) for name in bodies},
            pad_geom={s: m.geom(f"{s}_pad").id for s in ARMS},
            grip_eq={s: np.array([m.equality(f"grip_{s}_{i}").id for i in range(n)])
                     for s in ARMS})
