"""Command spaces (qdot = S(q) u) and the kinematic state the QP reads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_transport.kinematics.command_space import BaseFrameCommand, JointVelocityCommand
from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL, RobotModel
from hybrid_transport.kinematics.state import KinematicState


def test_base_frame_command_rotates_the_base_velocity_by_yaw(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    q = np.zeros(robot.nq)
    q[2] = math.pi / 2  # facing world +y
    qdot = command.joint_velocity(q, np.array([0.1, 0.0, 0.05, -0.3, 0.4]))
    np.testing.assert_allclose(qdot, [0.0, 0.1, 0.0, 0.05, -0.3, 0.4, 0.0, 0.0], atol=1e-15)


def test_selection_columns_are_orthonormal(robot: RobotModel) -> None:
    rng = np.random.default_rng(0)
    for command in (BaseFrameCommand(robot), JointVelocityCommand(robot)):
        for _ in range(20):
            S = command.selection(robot.random_configuration(rng))
            np.testing.assert_allclose(S.T @ S, np.eye(command.dim), atol=1e-14)


def test_joint_classification(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    # Arm joints map one to one to commands 2..4; base x, y mix; yaw and fingers are not moved.
    assert command.command_of_joint.tolist() == [-1, -1, -1, 2, 3, 4, -1, -1]
    assert command.mixed_joints.tolist() == [0, 1]
    full = JointVelocityCommand(robot)
    assert full.command_of_joint.tolist() == list(range(8))
    assert full.mixed_joints.tolist() == []


def test_clip_keeps_world_frame_base_velocities_in_range(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    q = np.zeros(robot.nq)
    q[2] = math.pi / 4
    u = command.clip_to_joint_velocity_limits(q, np.array([0.22, 0.22, 0.5, -2.0, 0.1]))
    qdot = command.joint_velocity(q, u)
    assert np.all(qdot <= robot.v_upper + 1e-15) and np.all(qdot >= robot.v_lower - 1e-15)
    # World x was 0 and world y 0.311: y is clipped to 0.22, the arm to its ranges.
    np.testing.assert_allclose(qdot[:2], [0.0, 0.22], atol=1e-15)
    np.testing.assert_allclose(u[2:], [0.2, -1.2, 0.1])
    # A command inside every range is unchanged.
    inside = np.array([0.1, -0.05, 0.1, 0.5, -1.0])
    np.testing.assert_allclose(command.clip_to_joint_velocity_limits(q, inside), inside, atol=1e-15)


def test_state_jacobian_is_the_command_space_derivative(robot: RobotModel) -> None:
    """J_u u equals the finite-difference motion of the frame when q moves along S u."""
    command = BaseFrameCommand(robot)
    state = KinematicState(robot, command, dt=0.05)
    rng = np.random.default_rng(1)
    fid = robot.frame_id(EE_FRAME)
    for _ in range(10):
        q = robot.random_configuration(rng, margin=0.01)
        u = rng.normal(size=command.dim)
        eps = 1e-7
        state.update(q + eps * command.joint_velocity(q, u))
        p_plus = state.frame_placement(fid).translation.copy()
        state.update(q)
        p = state.frame_placement(fid).translation.copy()
        np.testing.assert_allclose((p_plus - p) / eps, state.frame_jacobian(fid)[:3] @ u, atol=1e-5)


def test_state_caches_per_update_and_refreshes_on_the_next(robot: RobotModel) -> None:
    state = KinematicState(robot, BaseFrameCommand(robot), dt=0.05)
    fid = robot.frame_id(EE_FRAME)
    rng = np.random.default_rng(2)
    q1, q2 = robot.random_configuration(rng), robot.random_configuration(rng)
    state.update(q1)
    J1 = state.frame_jacobian(fid).copy()
    assert state.frame_jacobian(fid) is state.frame_jacobian(fid)
    state.update(q2)
    J2 = state.frame_jacobian(fid).copy()
    robot.update(q2)
    np.testing.assert_allclose(J2, robot.frame_jacobian(fid) @ state.command.selection(q2), atol=1e-14)
    assert not np.allclose(J1, J2)
    # LOCAL and LOCAL_WORLD_ALIGNED are cached separately.
    assert not np.allclose(state.frame_jacobian(fid, LOCAL), J2)


def test_state_refuses_a_bad_dt(robot: RobotModel) -> None:
    with pytest.raises(ValueError, match="dt"):
        KinematicState(robot, BaseFrameCommand(robot), dt=0.0)
