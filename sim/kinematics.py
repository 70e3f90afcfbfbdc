"""Arm kinematics with Pinocchio, from the same MJCF the MuJoCo scene uses.

Damped-least-squares IK on the pad's 6-D pose with joint limits: the pad points straight down
(tool z along world −z). Unreachable targets raise IKError with the remaining error.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from sim.arms import ARMS, arms_only_mjcf

# The pad faces the table: tool z along world −z. Tool x is free to follow the wrist; the pad
# is round, so yaw does not matter, and the IK only asks for the tool axis (5-D task).
DOWN = np.array([0.0, 0.0, -1.0])
MAX_STEP_RAD = 0.3


class IKError(ValueError):
    """The pad cannot reach this pose within the joint limits."""


@dataclass(frozen=True)
class IKResult:
    q: np.ndarray  # this arm's 6 joint angles
    position_error_m: float
    iterations: int


class DualArmKinematics:
    def __init__(self) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "arms.xml"
            path.write_text(arms_only_mjcf())
            self.model = pin.buildModelFromMJCF(str(path))
        self.data = self.model.createData()
        self.idx_q = {side: np.array([self.model.joints[self.model.getJointId(
            f"{side}_joint_{i}")].idx_q for i in range(1, 7)]) for side in ARMS}
        self.idx_v = {side: np.array([self.model.joints[self.model.getJointId(
            f"{side}_joint_{i}")].idx_v for i in range(1, 7)]) for side in ARMS}
        self.tcp = {side: self.model.getFrameId(f"{side}_tcp") for side in ARMS}
        self.frame_ids = {f.name: i for i, f in enumerate(self.model.frames)}
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def link_poses(self, q: dict[str, np.ndarray]) -> dict[str, pin.SE3]:
        """Each arm's base and links (frames ``{side}_base``, ``{side}_link1..6``) for joint
        angles by side: what the scene's mocap bodies and the viewer's meshes are posed by.
        One object per thread: the Pinocchio data inside is not shared."""
        qfull = pin.neutral(self.model)
        for side, q_arm in q.items():
            qfull[self.idx_q[side]] = q_arm
        pin.framesForwardKinematics(self.model, self.data, qfull)
        return {name: self.data.oMf[self.frame_ids[name]] for side in q
                for name in (f"{side}_base", *(f"{side}_link{i}" for i in range(1, 7)))}

    def tcp_pose(self, side: str, q_arm: np.ndarray) -> pin.SE3:
        q = pin.neutral(self.model)
        q[self.idx_q[side]] = q_arm
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tcp[side]].copy()

    def solve(
        self,
        side: str,
        target: np.ndarray,
        q_start: np.ndarray,
        *,
        tol_m: float = 1e-4,
        max_iter: int = 200,
        damping: float = 1e-3,
    ) -> IKResult:
        """Joint angles that put the pad at ``target`` (world, m) pointing down."""
        q = pin.neutral(self.model)
        iq, iv = self.idx_q[side], self.idx_v[side]
        q[iq] = q_start
        fid = self.tcp[side]
        err_p = np.inf
        for it in range(1, max_iter + 1):
            pin.framesForwardKinematics(self.model, self.data, q)
            pose = self.data.oMf[fid]
            err_p_vec = target - pose.translation
            z_axis = pose.rotation[:, 2]
            # Small-angle error of the tool axis: z × DOWN with DOWN = (0, 0, −1).
            err_r_vec = np.array([-z_axis[1], z_axis[0], 0.0])
            err_p = float(np.linalg.norm(err_p_vec))
            if err_p < tol_m and np.linalg.norm(err_r_vec) < 1e-3:
                return IKResult(q=q[iq].copy(), position_error_m=err_p, iterations=it)
            J = pin.computeFrameJacobian(self.model, self.data, q, fid,
                                         pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, iv]
            e = np.concatenate([err_p_vec, err_r_vec])
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
            norm = float(np.linalg.norm(dq))
            if norm > MAX_STEP_RAD:  # long steps overshoot into poor local minima
                dq *= MAX_STEP_RAD / norm
            q[iq] = np.clip(q[iq] + dq, self.lower[iq], self.upper[iq])
        raise IKError(
            f"{side} arm cannot reach ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}) m "
            f"pointing down: {err_p * 1000:.1f} mm short after {max_iter} iterations"
        )
