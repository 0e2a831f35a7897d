"""RobotModel: Pinocchio kinematics and limits agree with MuJoCo on the same MJCF."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_transport.kinematics.robot_model import (
    EE_FRAME,
    LEFT_FINGERTIP_FRAME,
    LOCAL,
    LOCAL_WORLD_ALIGNED,
    RIGHT_FINGERTIP_FRAME,
    RobotModel,
)

SITES = (EE_FRAME, LEFT_FINGERTIP_FRAME, RIGHT_FINGERTIP_FRAME)


@pytest.fixture(scope="module")
def mj(robot: RobotModel) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    return model, mujoco.MjData(model)


def _mujoco_qpos(robot: RobotModel, model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """MuJoCo qpos for Pinocchio's q, mapped joint by joint through the names."""
    qpos = np.zeros(model.nq)
    for name in robot.joint_names:
        qpos[model.jnt_qposadr[model.joint(name).id]] = q[robot.joint_index(name)]
    return qpos


def test_joint_order_and_sizes_follow_the_mjcf(robot: RobotModel, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, _ = mj
    assert robot.nq == robot.nv == model.nq == model.nv == 8
    assert robot.joint_names == tuple(model.joint(j).name for j in range(model.njnt))


def test_position_limits_are_the_mjcf_ranges(robot: RobotModel, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, _ = mj
    for j in range(model.njnt):
        index = robot.joint_index(model.joint(j).name)
        if model.jnt_limited[j]:
            assert robot.q_lower[index] == model.jnt_range[j, 0]
            assert robot.q_upper[index] == model.jnt_range[j, 1]
        else:
            assert robot.q_lower[index] == -np.inf and robot.q_upper[index] == np.inf


def test_velocity_limits_are_the_velocity_actuators_ctrlrange(robot: RobotModel) -> None:
    expected = {
        "base_x": 0.22,
        "base_y": 0.22,
        "base_yaw": 1.0,
        "arm_lift_joint": 0.2,
        "arm_flex_joint": 1.2,
        "wrist_flex_joint": 1.5,
    }
    for name, limit in expected.items():
        index = robot.joint_index(name)
        assert robot.v_upper[index] == pytest.approx(limit)
        assert robot.v_lower[index] == pytest.approx(-limit)
    # The fingers are driven by a torque motor on a tendon: no velocity limit.
    for name in ("hand_l_finger_joint", "hand_r_finger_joint"):
        assert np.isinf(robot.v_upper[robot.joint_index(name)])


def test_forward_kinematics_matches_mujoco(robot: RobotModel, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, data = mj
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = robot.random_configuration(rng)
        robot.update(q)
        data.qpos[:] = _mujoco_qpos(robot, model, q)
        mujoco.mj_kinematics(model, data)
        for site in SITES:
            placement = robot.frame_placement(robot.frame_id(site))
            sid = model.site(site).id
            np.testing.assert_allclose(placement.translation, data.site_xpos[sid], atol=1e-8)
            np.testing.assert_allclose(placement.rotation, data.site_xmat[sid].reshape(3, 3), atol=1e-8)


def test_frame_jacobians_match_mj_jacsite(robot: RobotModel, mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    model, data = mj
    rng = np.random.default_rng(1)
    dof_of_joint = [model.jnt_dofadr[model.joint(name).id] for name in robot.joint_names]
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(50):
        q = robot.random_configuration(rng)
        robot.update(q)
        data.qpos[:] = _mujoco_qpos(robot, model, q)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for site in (*SITES, "base_site"):
            mujoco.mj_jacSite(model, data, jacp, jacr, model.site(site).id)
            J = robot.frame_jacobian(robot.frame_id(site), LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(J[:3], jacp[:, dof_of_joint], atol=1e-8)
            np.testing.assert_allclose(J[3:], jacr[:, dof_of_joint], atol=1e-8)
            # LOCAL is the same twist in the frame's axes.
            R = robot.frame_placement(robot.frame_id(site)).rotation
            J_local = robot.frame_jacobian(robot.frame_id(site), LOCAL)
            np.testing.assert_allclose(R @ J_local[:3], J[:3], atol=1e-10)
            np.testing.assert_allclose(R @ J_local[3:], J[3:], atol=1e-10)


def test_jacobian_predicts_finite_difference_motion(robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    fid = robot.frame_id(EE_FRAME)
    q = robot.random_configuration(rng, margin=0.01)
    qdot = rng.normal(size=robot.nv)
    eps = 1e-7
    robot.update(q + eps * qdot)
    p_plus = robot.frame_position(fid)
    robot.update(q - eps * qdot)
    p_minus = robot.frame_position(fid)
    robot.update(q)
    v = robot.frame_jacobian(fid)[:3] @ qdot
    np.testing.assert_allclose((p_plus - p_minus) / (2 * eps), v, atol=1e-6)


def test_random_configurations_respect_limits(robot: RobotModel) -> None:
    rng = np.random.default_rng(3)
    qs = np.array([robot.random_configuration(rng) for _ in range(500)])
    finite = np.isfinite(robot.q_lower)
    assert np.all(qs[:, finite] >= robot.q_lower[finite])
    assert np.all(qs[:, finite] <= robot.q_upper[finite])
    assert np.all(np.abs(qs[:, 2]) <= np.pi)


def test_bad_input_is_refused(robot: RobotModel) -> None:
    with pytest.raises(ValueError, match="unknown frame"):
        robot.frame_id("no_such_site")
    with pytest.raises(ValueError, match="unknown joint"):
        robot.joint_index("no_such_joint")
    with pytest.raises(ValueError, match="not found"):
        RobotModel("/nonexistent/robot.xml")
    with pytest.raises(ValueError, match="margin"):
        robot.random_configuration(np.random.default_rng(0), margin=0.1)
