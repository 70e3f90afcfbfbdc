"""Pinocchio and MuJoCo agree on the arms; IK reaches the table and refuses the unreachable."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.arms import ARMS, arms_only_mjcf
from sim.kinematics import DualArmKinematics, IKError


@pytest.fixture(scope="module")
def kin() -> DualArmKinematics:
    return DualArmKinematics()


def test_pinocchio_and_mujoco_agree_on_tool_poses(kin: DualArmKinematics) -> None:
    model = mujoco.MjModel.from_xml_string(arms_only_mjcf())
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(kin.lower, kin.upper)
        data.qpos[:] = q  # the MJCF joint order is left 1–6, right 1–6, as Pinocchio's
        mujoco.mj_kinematics(model, data)
        for side in ARMS:
            pose = kin.tcp_pose(side, q[kin.idx_q[side]])
            assert np.allclose(pose.translation, data.site(f"{side}_tcp").xpos, atol=1e-9)


@pytest.mark.parametrize("side", ARMS)
def test_ik_reaches_table_points_within_a_millimetre(kin: DualArmKinematics, side: str) -> None:
    rng = np.random.default_rng(1)
    for xy in rng.uniform(-0.2, 0.2, size=(25, 2)):
        target = np.array([*xy, 0.004])
        sol = kin.solve(side, target, np.zeros(6))
        pose = kin.tcp_pose(side, sol.q)
        assert np.linalg.norm(pose.translation - target) < 1e-3
        assert pose.rotation[:, 2] == pytest.approx([0, 0, -1], abs=2e-3)  # pad faces down
        assert np.all(sol.q >= kin.lower[kin.idx_q[side]] - 1e-9)
        assert np.all(sol.q <= kin.upper[kin.idx_q[side]] + 1e-9)


def test_ik_refuses_unreachable_points(kin: DualArmKinematics) -> None:
    with pytest.raises(IKError, match=r"left arm cannot reach .* pointing down"):
        kin.solve("left", np.array([1.6, 0.0, 0.0]), np.zeros(6))
    with pytest.raises(IKError, match="right arm cannot reach"):
        kin.solve("right", np.array([0.0, 0.0, 2.0]), np.zeros(6))
