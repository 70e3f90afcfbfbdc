"""The simulated VS-087 pair behind `flatcell.control.DualArm`: Pinocchio IK poses the arms,
MuJoCo mocap pads touch the cloth.

The arms are kinematic (they touch nothing; only the pads do), posed by IK at every control
step from their current joints. Grip model: friction alone slips on MuJoCo flex cloth (the pads
dragged it 10–56% of their travel), so while a pad presses, the cloth vertices under it are tied
to it by connect (ball-joint) equality constraints, made active at grip and inactive at release:
a model choice standing in for the soft pad's grip on a real table.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import pinocchio as pin

from flatcell.control import SIDES, Unreachable
from sim.kinematics import DualArmKinematics, IKError
from sim.states import VERTEX_RADIUS_M

if TYPE_CHECKING:
    from sim.cell import SimCell

HOME = {"left": np.array([-0.45, 0.0, 0.2]), "right": np.array([0.45, 0.0, 0.2])}


class SimDualArm:
    """The arms of one SimCell (its model and data); ticks step the cell's physics."""

    def __init__(self, cell: SimCell, *, grip_vertices: int = 3, fly: bool = False,
                 fly_speed_m_s: float = 0.5) -> None:
        self.cell = cell
        self.kin = DualArmKinematics()
        self.q = {side: np.zeros(6) for side in SIDES}
        self.q_home = {side: self.kin.solve(side, HOME[side], self.q[side]).q for side in SIDES}
        self.grip_vertices = grip_vertices
        self.fly = fly  # the naive baseline: free-space moves simulated with the physics on
        self.fly_speed_m_s = fly_speed_m_s
        self.refuse_next = False  # a fault drill: the next travel is Unreachable

    # ---- DualArm -------------------------------------------------------------------------
    @property
    def control_period_s(self) -> float:
        return float(self.cell.model.opt.timestep)

    def tool_position(self, side: str) -> np.ndarray:
        return self.cell.data.mocap_pos[self.cell.index.mocap[f"{side}_pad"]].copy()

    def travel(self, targets: Mapping[str, np.ndarray]) -> None:
        """Moves in the air take no simulated time (viewers animate them), unless ``fly``."""
        if self.refuse_next:
            self.refuse_next = False
            raise Unreachable("fault drill: the arms refuse this move")
        if self.fly:
            start = {s: self.tool_position(s) for s in targets}
            dist = max(float(np.linalg.norm(targets[s] - start[s])) for s in targets)
            n = max(1, int(dist / (self.fly_speed_m_s * self.control_period_s)))
            for k in range(1, n + 1):
                self.servo({s: start[s] + (targets[s] - start[s]) * k / n for s in targets})
                self.tick()
        self.servo(targets)
        mujoco.mj_forward(self.cell.model, self.cell.data)

    def servo(self, targets: Mapping[str, np.ndarray]) -> None:
        for side, point in targets.items():
            self.place_pad(side, np.asarray(point, dtype=float))

    def tick(self, n: int = 1) -> None:
        self.cell.step(n)

    def wrench(self, side: str) -> np.ndarray:
        """Grip constraint forces (applied at the gripped vertices) plus contact forces (at the
        contact points), with their torques about the pad's face centre."""
        d, m, idx = self.cell.data, self.cell.model, self.cell.index
        pad = self.tool_position(side)
        force, torque = np.zeros(3), np.zeros(3)
        eqs = idx.grip_eq[side]
        active = eqs[d.eq_active[eqs] == 1]
        if len(active):
            rows = np.nonzero((d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                              & np.isin(d.efc_id, active))[0]
            # Connect rows come in xyz triples in world axes, in the order of efc_id; efc_force
            # acts on body1 (the pad) with the sign of J = J_body1 − J_body2.
            f = d.efc_force[rows].reshape(-1, 3)
            eq_ids = d.efc_id[rows][::3]
            vertex = np.array([int(np.flatnonzero(eqs == e)[0]) for e in eq_ids])
            at = self.cell.cloth()[vertex]
            force += f.sum(axis=0)
            torque += np.cross(at - pad, f).sum(axis=0)
        if d.ncon:
            geoms = d.contact.geom[: d.ncon]
            g = idx.pad_geom[side]
            f6 = np.empty(6)
            for i in np.nonzero((geoms[:, 0] == g) | (geoms[:, 1] == g))[0]:
                mujoco.mj_contactForce(m, d, int(i), f6)
                world = d.contact.frame[i].reshape(3, 3).T @ f6[:3]
                world = world if geoms[i, 0] == g else -world
                force += world
                torque += np.cross(d.contact.pos[i] - pad, world)
        return np.concatenate([force, torque])

    def joint_positions(self, side: str) -> np.ndarray:
        return self.q[side].copy()

    def grip(self, side: str) -> None:
        """Tie the cloth vertices nearest under the pad to it."""
        m, d, idx = self.cell.model, self.cell.data, self.cell.index
        pad = self.tool_position(side)
        cloth = self.cell.cloth()
        under = np.argsort(np.linalg.norm(cloth[:, :2] - pad[:2], axis=1))[: self.grip_vertices]
        for v in under:
            eq = idx.grip_eq[side][v]
            m.eq_data[eq, 0:3] = cloth[v] - pad  # anchor in the pad's frame
            m.eq_data[eq, 3:6] = 0.0  # the vertex body's origin is the vertex
            d.eq_active[eq] = 1

    def release(self, side: str) -> None:
        self.cell.data.eq_active[self.cell.index.grip_eq[side]] = 0

    def go_home(self) -> None:
        for side in SIDES:
            self.pose_arm(side, self.q_home[side])
            mid = self.cell.index.mocap[f"{side}_pad"]
            self.cell.data.mocap_pos[mid] = HOME[side]
            self.cell.data.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(self.cell.model, self.cell.data)

    def surface_height(self, xy: np.ndarray) -> float:
        """Top of the cloth under a point: the highest of the three nearest vertices."""
        cloth = self.cell.cloth()
        near = np.argsort(np.linalg.norm(cloth[:, :2] - xy, axis=1))[:3]
        return float(cloth[near, 2].max() + VERTEX_RADIUS_M)

    # ---- posing --------------------------------------------------------------------------
    def pose_arm(self, side: str, q: np.ndarray) -> None:
        """Joint angles for one arm; its links' mocap bodies follow."""
        self.q[side] = q
        for name, placement in self.kin.link_poses({side: q}).items():
            self._set_mocap(f"{name}_vis", placement)

    def _set_mocap(self, body: str, placement: pin.SE3) -> None:
        mid = self.cell.index.mocap[body]
        self.cell.data.mocap_pos[mid] = placement.translation
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, placement.rotation.reshape(-1))
        self.cell.data.mocap_quat[mid] = quat

    def place_pad(self, side: str, point: np.ndarray) -> None:
        """The pad's contact face at ``point``, the arm posed by IK to carry it there.

        IK starts from the arm's current joints (a smooth path); if that local solve fails it
        starts again from the home pose before giving up.
        """
        try:
            sol = self.kin.solve(side, point, self.q[side])
        except IKError:
            try:
                sol = self.kin.solve(side, point, self.q_home[side])
            except IKError as exc:
                raise Unreachable(str(exc)) from None
        self.pose_arm(side, sol.q)
        mid = self.cell.index.mocap[f"{side}_pad"]
        self.cell.data.mocap_pos[mid] = point
        self.cell.data.mocap_quat[mid] = (1.0, 0.0, 0.0, 0.0)
