"""The assembled differential-IK QP: pose tracking, agreement with mink, every solver alike."""

from __future__ import annotations

import warnings

import mink
import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hybrid_transport.kinematics.command_space import BaseFrameCommand, JointVelocityCommand
from hybrid_transport.kinematics.limits import (
    AccelerationLimit,
    HalfSpaceLimit,
    JointPositionLimit,
    JointVelocityLimit,
)
from hybrid_transport.kinematics.qp import SOLVERS, DifferentialIK, QPStatus, QuadraticProgram
from hybrid_transport.kinematics.robot_model import BASE_JOINTS, EE_FRAME, FINGER_JOINTS, RobotModel
from hybrid_transport.kinematics.tasks import FramePoseTask, PostureTask, ReferenceTrackingTask

DT = 0.05
POSTURE_WEIGHT = 1e-2


def _pose_ik(robot: RobotModel, command, posture_target: np.ndarray, solver: str = "daqp_direct") -> DifferentialIK:
    tasks = [
        FramePoseTask(robot, EE_FRAME, position_weight=1.0, orientation_weight=1.0, gain=1.0),
        PostureTask(robot, weight=POSTURE_WEIGHT, gain=1.0, target=posture_target),
    ]
    limits = [JointPositionLimit(robot, command, gain=0.95), JointVelocityLimit(robot, command)]
    return DifferentialIK(robot, command, tasks, limits, DT, solver=solver, damping=1e-12)


@pytest.mark.parametrize("command_kind", ["joint_velocity", "base_frame"])
def test_iterating_the_qp_reaches_a_pose_target(robot: RobotModel, command_kind: str) -> None:
    rng = np.random.default_rng(0)
    command = JointVelocityCommand(robot) if command_kind == "joint_velocity" else BaseFrameCommand(robot)
    fid = robot.frame_id(EE_FRAME)
    for _ in range(3):
        q = robot.random_configuration(rng, margin=0.01)
        q_goal = robot.random_configuration(rng, margin=0.01)
        q_goal[:2] = q[:2] + rng.uniform(-0.3, 0.3, size=2)
        if command_kind == "base_frame":
            q_goal[2] = q[2]  # no yaw command: the target must share the heading
        robot.update(q_goal)
        target = robot.frame_placement(fid).copy()
        ik = DifferentialIK(
            robot,
            command,
            [FramePoseTask(robot, EE_FRAME, gain=0.5, target=target)],
            [JointPositionLimit(robot, command), JointVelocityLimit(robot, command)],
            DT,
            damping=1e-6,
        )
        for _ in range(600):
            result = ik.solve(q)
            assert result.status is QPStatus.SOLVED
            q = q + command.joint_velocity(q, result.u) * DT
        robot.update(q)
        error = pin.log6(target.actInv(robot.frame_placement(fid))).vector
        assert np.linalg.norm(error[:3]) < 1e-3
        assert np.linalg.norm(error[3:]) < 1e-2
        finite = np.isfinite(robot.q_lower)
        assert np.all(q[finite] >= robot.q_lower[finite] - 1e-9)
        assert np.all(q[finite] <= robot.q_upper[finite] + 1e-9)


def _mink_step(
    robot: RobotModel, q: np.ndarray, target: pin.SE3, posture_target: np.ndarray, frozen: list[str]
) -> np.ndarray:
    """mink's solve_ik on the same problem: FrameTask + PostureTask, ConfigurationLimit + VelocityLimit."""
    model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    configuration = mink.Configuration(model, q)
    frame_task = mink.FrameTask(EE_FRAME, "site", position_cost=1.0, orientation_cost=1.0, gain=1.0, lm_damping=0.0)
    frame_task.set_target(
        mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(target.rotation), target.translation)
    )
    posture = mink.PostureTask(model, cost=np.sqrt(POSTURE_WEIGHT))  # mink's cost multiplies the residual
    posture.set_target(posture_target)
    velocities = {
        name: float(robot.v_upper[robot.joint_index(name)])
        for name in robot.joint_names
        if np.isfinite(robot.v_upper[robot.joint_index(name)])
    }
    limits = [mink.ConfigurationLimit(model, gain=0.95), mink.VelocityLimit(model, velocities)]
    constraints = []
    if frozen:
        dofs = [int(model.jnt_dofadr[model.joint(name).id]) for name in frozen]
        constraints.append(mink.DofFreezingTask(model, dof_indices=dofs))
    return mink.solve_ik(
        configuration, [frame_task, posture], DT, "daqp", damping=1e-12, limits=limits, constraints=constraints
    )


@pytest.mark.parametrize("command_kind", ["joint_velocity", "base_frame"])
def test_one_step_agrees_with_mink(robot: RobotModel, command_kind: str) -> None:
    """Same cost and limits (mink works in displacements; the minimiser is the same velocity)."""
    rng = np.random.default_rng(1)
    if command_kind == "joint_velocity":
        command, frozen = JointVelocityCommand(robot), []
    else:
        command, frozen = BaseFrameCommand(robot), [BASE_JOINTS[2], *FINGER_JOINTS]
    fid = robot.frame_id(EE_FRAME)
    active = 0
    for _ in range(20):
        q = robot.random_configuration(rng)
        robot.update(robot.random_configuration(rng))
        target = robot.frame_placement(fid).copy()
        posture_target = robot.random_configuration(rng)
        ik = _pose_ik(robot, command, posture_target)
        ik.tasks[0].set_target(target)
        result = ik.solve(q)
        assert result.status is QPStatus.SOLVED
        v_ours = command.joint_velocity(q, result.u)
        v_mink = _mink_step(robot, q, target, posture_target, frozen)
        np.testing.assert_allclose(v_ours, v_mink, atol=1e-4)
        active += ik.qp.violation(result.u) > -1e-9  # some limit is active at the solution
    assert active >= 10  # the comparison covered constrained solutions, not only free ones


def _filter_like_ik(robot: RobotModel, solver: str) -> DifferentialIK:
    command = BaseFrameCommand(robot)
    accel = np.array([0.5, 0.5, 0.4, 2.5, 3.0])
    decel = np.full(robot.nv, np.inf)
    decel[3:6] = accel[2:]
    tasks = [ReferenceTrackingTask(robot, 5, EE_FRAME, twist_weight=[1, 1, 1, 0.04, 0.04, 0.04])]
    limits = [
        JointPositionLimit(robot, command, max_deceleration=decel),
        JointVelocityLimit(robot, command),
        AccelerationLimit(command, accel),
        HalfSpaceLimit(robot, [(EE_FRAME, (0.0, 0.0, 0.0))], offset=0.45),
    ]
    return DifferentialIK(robot, command, tasks, limits, DT, solver=solver, damping=0.0)


def test_every_solver_gives_the_same_answer(robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    problems = []
    for _ in range(60):
        q = robot.random_configuration(rng, margin=0.01)
        q[3] = rng.uniform(0.3, 0.69)  # hand high enough for the half-space to be satisfiable
        u_ref = rng.uniform([-0.4, -0.4, -0.3, -1.5, -2.0], [0.4, 0.4, 0.3, 1.5, 2.0])
        u_prev = np.clip(u_ref + rng.normal(scale=0.2, size=5), -0.2, 0.2)
        problems.append((q, u_ref, u_prev))
    answers = {}
    for solver in SOLVERS:
        ik = _filter_like_ik(robot, solver)
        outputs = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # qpsolvers' sparse-conversion notes for OSQP
            for q, u_ref, u_prev in problems:
                ik.tasks[0].set_reference(u_ref)
                result = ik.solve(q, u_prev)
                outputs.append(result.u if result.status is QPStatus.SOLVED else np.full(5, np.nan))
        answers[solver] = np.array(outputs)
    reference = answers["daqp_direct"]
    assert np.isfinite(reference).all(axis=1).sum() >= 35
    for solver, output in answers.items():
        # Every solver solves the same problems (the rest are infeasible: half-space out of reach).
        np.testing.assert_array_equal(np.isfinite(output).all(axis=1), np.isfinite(reference).all(axis=1))
        solved = np.isfinite(reference).all(axis=1)
        np.testing.assert_allclose(output[solved], reference[solved], atol=1e-5, err_msg=solver)


def test_crossed_bounds_are_reported_infeasible(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    ik = DifferentialIK(
        robot,
        command,
        [ReferenceTrackingTask(robot, 5, EE_FRAME)],
        [JointPositionLimit(robot, command), AccelerationLimit(command, np.full(5, 0.1))],
        DT,
    )
    q = np.zeros(robot.nq)
    q[3:6] = [0.69, -1.0, 0.0]  # lift at its upper limit ...
    result = ik.solve(q, u_prev=np.array([0.0, 0.0, 0.2, 0.0, 0.0]))  # ... while rising fast
    assert result.status is QPStatus.INFEASIBLE
    np.testing.assert_array_equal(result.u, 0.0)


def test_quadratic_program_helpers() -> None:
    qp = QuadraticProgram(2, 1)
    qp.lower[:] = [-1.0, -1.0]
    qp.upper[:] = [1.0, 1.0]
    qp.G[0] = [1.0, 1.0]
    qp.h[0] = 1.5
    assert qp.violation(np.array([0.5, 0.5])) < 0.0
    assert qp.violation(np.array([1.0, 1.0])) == pytest.approx(0.5)
    assert qp.violation(np.array([-1.25, 0.0])) == pytest.approx(0.25)
    assert not qp.bounds_crossed()
    qp.lower[0] = 2.0
    assert qp.bounds_crossed()


def test_unknown_solver_is_refused(robot: RobotModel) -> None:
    with pytest.raises(ValueError, match="unknown QP solver"):
        DifferentialIK(robot, BaseFrameCommand(robot), [], [], DT, solver="cplex")
    with pytest.raises(ValueError, match="damping"):
        DifferentialIK(robot, BaseFrameCommand(robot), [], [], DT, damping=-1.0)
