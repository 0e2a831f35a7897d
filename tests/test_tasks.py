"""QP cost terms: each task's minimiser is the velocity its docstring promises."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_transport.kinematics.command_space import BaseFrameCommand, JointVelocityCommand
from hybrid_transport.kinematics.qp import DifferentialIK, QPStatus
from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL_WORLD_ALIGNED, RobotModel
from hybrid_transport.kinematics.state import KinematicState
from hybrid_transport.kinematics.tasks import (
    BasePoseTask,
    FramePoseTask,
    FramePositionTask,
    PostureTask,
    ReferenceTrackingTask,
)

DT = 0.05


def _unconstrained(robot: RobotModel, tasks: list, command=None) -> DifferentialIK:
    command = command if command is not None else JointVelocityCommand(robot)
    return DifferentialIK(robot, command, tasks, [], DT, damping=1e-12)


def test_frame_position_task_asks_for_the_first_order_step(robot: RobotModel) -> None:
    rng = np.random.default_rng(0)
    q = robot.random_configuration(rng, margin=0.02)
    robot.update(q)
    fid = robot.frame_id(EE_FRAME)
    p = robot.frame_position(fid)
    target = p + np.array([0.02, -0.01, 0.03])
    task = FramePositionTask(robot, EE_FRAME, gain=0.5, target=target)
    result = _unconstrained(robot, [task]).solve(q)
    assert result.status is QPStatus.SOLVED
    J_p = robot.frame_jacobian(fid, LOCAL_WORLD_ALIGNED)[:3]
    np.testing.assert_allclose(J_p @ result.u, 0.5 * (target - p) / DT, atol=1e-6)


def test_frame_pose_task_is_zero_at_the_target_and_contracts_the_error(robot: RobotModel) -> None:
    rng = np.random.default_rng(1)
    q = robot.random_configuration(rng, margin=0.02)
    robot.update(q)
    fid = robot.frame_id(EE_FRAME)
    task = FramePoseTask(robot, EE_FRAME, target=robot.frame_placement(fid))
    ik = _unconstrained(robot, [task])
    np.testing.assert_allclose(ik.solve(q).u, 0.0, atol=1e-9)

    # A reachable target (the robot has no roll joint): the pose at a nearby configuration.
    # A dead-beat step leaves a second-order error: 10x smaller offsets, ~100x smaller residuals.
    direction = rng.normal(size=robot.nq)
    residuals = []
    for scale in (1e-2, 1e-3):
        robot.update(q + scale * direction)
        task.set_target(robot.frame_placement(fid))
        ik.state.update(q)
        error_before = np.linalg.norm(task.error(ik.state))
        ik.state.update(q + ik.solve(q).u * DT)
        residuals.append(np.linalg.norm(task.error(ik.state)) / error_before)
    assert residuals[0] < 0.05
    assert residuals[1] < 0.2 * residuals[0]


def test_base_pose_task_wraps_yaw(robot: RobotModel) -> None:
    q = np.zeros(robot.nq)
    q[:3] = [0.1, -0.2, 3.0]
    target = np.array([0.15, -0.2, 3.0 + 0.1 - 2.0 * math.pi])  # 0.1 rad ahead, written one turn back
    task = BasePoseTask(robot, gain=1.0, target=target)
    posture = PostureTask(robot, weight=np.r_[0, 0, 0, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3], target=q)
    u = _unconstrained(robot, [task, posture]).solve(q).u
    np.testing.assert_allclose(u[:3], [0.05 / DT, 0.0, 0.1 / DT], atol=1e-6)


def test_posture_task_minimiser(robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    q = robot.random_configuration(rng)
    q_t = robot.random_configuration(rng)
    u = _unconstrained(robot, [PostureTask(robot, weight=2.0, gain=0.3, target=q_t)]).solve(q).u
    np.testing.assert_allclose(u, 0.3 * (q_t - q) / DT, atol=1e-8)


def test_reference_tracking_hessian_and_minimiser(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    rng = np.random.default_rng(3)
    twist_w = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    joint_w = np.array([0.01, 0.02, 0.03, 0.04, 0.05])
    task = ReferenceTrackingTask(robot, command.dim, EE_FRAME, twist_weight=twist_w, joint_weight=joint_w)
    ik = _unconstrained(robot, [task], command)
    for _ in range(5):
        q = robot.random_configuration(rng)
        u_ref = rng.uniform(-0.2, 0.2, size=command.dim)
        task.set_reference(u_ref)
        np.testing.assert_allclose(ik.solve(q).u, u_ref, atol=1e-9)
        state = KinematicState(robot, command, DT)
        state.update(q)
        robot.update(q)
        J_u = robot.frame_jacobian(robot.frame_id(EE_FRAME)) @ command.selection(q)
        expected = J_u.T @ np.diag(twist_w) @ J_u + np.diag(joint_w)
        np.testing.assert_allclose(task.hessian(state), expected, atol=1e-12)


def test_task_definitions_are_validated(robot: RobotModel) -> None:
    with pytest.raises(ValueError, match="gain"):
        FramePositionTask(robot, EE_FRAME, gain=0.0)
    with pytest.raises(ValueError, match="weight"):
        PostureTask(robot, weight=-1.0)
    with pytest.raises(ValueError, match="shape"):
        ReferenceTrackingTask(robot, 5, EE_FRAME, twist_weight=np.ones(5))
    with pytest.raises(ValueError, match="unknown frame"):
        FramePoseTask(robot, "nowhere")
    with pytest.raises(ValueError, match="target"):
        FramePositionTask(robot, EE_FRAME, target=[0.0, np.nan, 0.0])
    ik = _unconstrained(robot, [FramePoseTask(robot, EE_FRAME)])
    with pytest.raises(ValueError, match="no target"):
        ik.solve(np.zeros(robot.nq))
