"""QP constraints: each limit's bounds and rows say what its docstring says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hybrid_transport.kinematics.command_space import BaseFrameCommand, JointVelocityCommand
from hybrid_transport.kinematics.limits import (
    UNBOUNDED,
    AccelerationLimit,
    HalfSpaceLimit,
    JointPositionLimit,
    JointVelocityLimit,
    KeepOutLimit,
    braking_velocity_bounds,
)
from hybrid_transport.kinematics.qp import DifferentialIK, QPStatus
from hybrid_transport.kinematics.robot_model import BASE_FRAME, EE_FRAME, RobotModel
from hybrid_transport.kinematics.state import KinematicState
from hybrid_transport.kinematics.tasks import FramePositionTask, PostureTask

DT = 0.05


def _joint_bounds(q: float, q_min: float, q_max: float, gain_over_dt: float, a_dt: float, scale: float):
    """braking_velocity_bounds for one joint without a return cap."""
    return braking_velocity_bounds(q, q_min, q_max, gain_over_dt, a_dt, scale)


def _bounds(limit, state: KinematicState) -> tuple[np.ndarray, np.ndarray]:
    lower = np.full(state.command.dim, -UNBOUNDED)
    upper = np.full(state.command.dim, UNBOUNDED)
    limit.compute_qp_bounds(state, lower, upper)
    return lower, upper


@settings(max_examples=500, deadline=None)
@given(
    gap=st.floats(0.0, 3.0),
    fraction=st.floats(0.0, 1.0),
    accel=st.floats(0.05, 20.0),
    dt=st.floats(0.001, 0.2),
    gain=st.floats(0.05, 1.0),
)
def test_braking_bound_is_viable(gap: float, fraction: float, accel: float, dt: float, gain: float) -> None:
    """Any velocity allowed now can still brake by a*dt at the next step, and never crosses the limit."""
    a_dt, scale = accel * dt, 2.0 * gain / (accel * dt * dt)
    _, beta = _joint_bounds(0.0, -10.0, gap, gain / dt, a_dt, scale)
    u = fraction * beta
    assert u * dt <= gain * gap + 1e-12
    _, beta_next = _joint_bounds(0.0, -10.0, gap - u * dt, gain / dt, a_dt, scale)
    assert u - a_dt <= beta_next + 1e-9


def test_braking_bound_tends_to_the_plain_bound(robot: RobotModel) -> None:
    lo, hi = _joint_bounds(0.3, 0.0, 0.69, 0.95 / DT, 1e9 * DT, 2 * 0.95 / (1e9 * DT * DT))
    assert hi == pytest.approx(0.95 * 0.39 / DT, rel=1e-6)
    assert lo == pytest.approx(-0.95 * 0.3 / DT, rel=1e-6)
    # Past a limit: a return is asked for.
    lo, hi = _joint_bounds(0.70, 0.0, 0.69, 0.95 / DT, 0.02, 2 * 0.95 / (0.02 * DT))
    assert hi == pytest.approx(-0.95 * 0.01 / DT)
    # ... at most at the return cap.
    _, hi = braking_velocity_bounds(0.9, 0.0, 0.69, 0.95 / DT, 0.02, 1.0, 0.2)
    assert hi == pytest.approx(-0.2)


def test_joint_position_limit_shrinks_near_a_limit(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    state = KinematicState(robot, command, DT)
    limit = JointPositionLimit(robot, command, gain=1.0)
    q = np.zeros(robot.nq)
    q[3:6] = [0.69 - 0.001, -1.0, -1.92 + 0.002]
    state.update(q)
    lower, upper = _bounds(limit, state)
    np.testing.assert_allclose(upper[2:], [0.001 / DT, 1.0 / DT, (1.22 + 1.92 - 0.002) / DT])
    np.testing.assert_allclose(lower[2:], [-(0.69 - 0.001) / DT, -(2.62 - 1.0) / DT, -0.002 / DT])
    assert np.all(lower[:2] == -UNBOUNDED) and np.all(upper[:2] == UNBOUNDED)  # the base is unlimited
    assert limit.num_rows == 0


def test_joint_velocity_limit_bounds_arm_and_rows_for_the_rotated_base(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    state = KinematicState(robot, command, DT)
    limit = JointVelocityLimit(robot, command)
    q = np.zeros(robot.nq)
    q[2] = 0.7
    state.update(q)
    lower, upper = _bounds(limit, state)
    np.testing.assert_allclose(upper[2:], [0.2, 1.2, 1.5])
    np.testing.assert_allclose(lower[2:], [-0.2, -1.2, -1.5])
    G, h = np.zeros((limit.num_rows, command.dim)), np.zeros(limit.num_rows)
    limit.compute_qp_inequalities(state, G, h)
    assert limit.num_rows == 4
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = rng.uniform(-0.4, 0.4, size=command.dim)
        world = command.joint_velocity(q, u)[:2]
        assert bool(np.all(G @ u <= h)) == bool(np.all(np.abs(world) <= 0.22))


def test_acceleration_limit_and_its_yielding_form(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    state = KinematicState(robot, command, DT)
    accel = np.array([0.5, 0.5, 0.4, 2.5, 3.0])
    strict = AccelerationLimit(command, accel)
    state.update(np.zeros(robot.nq), None)
    lower, upper = _bounds(strict, state)
    assert np.all(lower == -UNBOUNDED)  # no previous command: inactive
    u_prev = np.array([0.1, 0.0, 0.1, 1.0, -1.0])
    state.update(np.zeros(robot.nq), u_prev)
    lower, upper = _bounds(strict, state)
    np.testing.assert_allclose(lower, u_prev - accel * DT)
    np.testing.assert_allclose(upper, u_prev + accel * DT)

    # Yielding: other bounds say flex <= 0.2 (far below 1.0 - 0.125): flex is pinned to 0.2.
    yielding = AccelerationLimit(command, accel, yielding=True)
    lower = np.full(5, -UNBOUNDED)
    upper = np.array([UNBOUNDED, UNBOUNDED, UNBOUNDED, 0.2, UNBOUNDED])
    yielding.compute_qp_bounds(state, lower, upper)
    assert yielding.yielded
    assert lower[3] == upper[3] == 0.2
    np.testing.assert_allclose(lower[[0, 1, 2, 4]], (u_prev - accel * DT)[[0, 1, 2, 4]])
    # The strict form would have crossed the bounds instead.
    lower = np.full(5, -UNBOUNDED)
    upper = np.array([UNBOUNDED, UNBOUNDED, UNBOUNDED, 0.2, UNBOUNDED])
    strict.compute_qp_bounds(state, lower, upper)
    assert lower[3] > upper[3]


def test_half_space_row_is_the_predicted_position_test(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    state = KinematicState(robot, command, DT)
    rng = np.random.default_rng(1)
    q = robot.random_configuration(rng, margin=0.02)
    state.update(q)
    p = state.frame_placement(robot.frame_id(EE_FRAME)).translation.copy()
    limit = HalfSpaceLimit(robot, [(EE_FRAME, (0.0, 0.0, 0.0))], normal=(0.0, 0.0, 2.0), offset=p[2] - 0.01)
    G, h = np.zeros((1, 5)), np.zeros(1)
    limit.compute_qp_inequalities(state, G, h)
    J_p = state.frame_jacobian(robot.frame_id(EE_FRAME))[:3]
    for _ in range(200):
        u = rng.uniform(-0.5, 0.5, size=5)
        predicted_z = p[2] + (J_p @ u)[2] * DT
        assert bool(G[0] @ u <= h[0] + 1e-12) == bool(predicted_z >= p[2] - 0.01 - 1e-12)


def test_keep_out_row_is_inactive_without_a_point(robot: RobotModel) -> None:
    state = KinematicState(robot, BaseFrameCommand(robot), DT)
    state.update(np.zeros(robot.nq))
    limit = KeepOutLimit(robot, BASE_FRAME, distance=0.5)
    G, h = np.ones((1, 5)), np.zeros(1)
    limit.compute_qp_inequalities(state, G, h)
    assert np.all(G == 0.0) and h[0] == UNBOUNDED


def _rollout(ik: DifferentialIK, q: np.ndarray, steps: int) -> list[np.ndarray]:
    qs = [q]
    for _ in range(steps):
        result = ik.solve(q)
        assert result.status is QPStatus.SOLVED
        q = q + ik.command.joint_velocity(q, result.u) * ik.state.dt
        qs.append(q)
    return qs


def test_half_space_keeps_the_end_effector_above_the_table(robot: RobotModel) -> None:
    """A position task pulls the hand 0.3 m below the table; the hand stops on the table plane."""
    command = BaseFrameCommand(robot)
    q = np.zeros(robot.nq)
    q[3:6] = [0.2, -1.2, -0.4]
    robot.update(q)
    p = robot.frame_position(robot.frame_id(EE_FRAME))
    table = p[2] - 0.1
    task = FramePositionTask(robot, EE_FRAME, gain=0.5, target=p - np.array([0.0, 0.0, 0.4]))
    limits = [
        JointPositionLimit(robot, command),
        JointVelocityLimit(robot, command),
        HalfSpaceLimit(robot, [(EE_FRAME, (0.0, 0.0, 0.0))], offset=table),
    ]
    posture = PostureTask(robot, weight=1e-3, target=q)
    ik = DifferentialIK(robot, command, [task, posture], limits, DT)
    heights = []
    for qk in _rollout(ik, q, 100):
        robot.update(qk)
        heights.append(robot.frame_position(robot.frame_id(EE_FRAME))[2])
    assert min(heights) >= table - 2e-3  # linearisation error only
    assert heights[-1] == pytest.approx(table, abs=5e-3)  # it did press down to the plane


def test_keep_out_keeps_the_base_away_from_a_point(robot: RobotModel) -> None:
    command = JointVelocityCommand(robot)
    q = np.zeros(robot.nq)
    obstacle = np.array([1.0, 0.05, 0.0])
    keep_out = KeepOutLimit(robot, BASE_FRAME, distance=0.6, point=obstacle)
    task = FramePositionTask(robot, BASE_FRAME, gain=0.3, target=np.array([2.0, 0.0, 0.0]))
    posture = PostureTask(robot, weight=1e-3, target=q)
    ik = DifferentialIK(robot, command, [task, posture], [JointVelocityLimit(robot, command), keep_out], DT)
    qs = _rollout(ik, q, 150)
    distances = [math.hypot(qk[0] - obstacle[0], qk[1] - obstacle[1]) for qk in qs]
    assert min(distances) >= 0.6 - 1e-9  # the planar distance is convex: the linearisation is conservative
    assert min(distances) < 0.61  # the limit was active
    assert qs[-1][0] > obstacle[0]  # and the base went round the point


def test_limit_definitions_are_validated(robot: RobotModel) -> None:
    command = BaseFrameCommand(robot)
    with pytest.raises(ValueError, match="gain"):
        JointPositionLimit(robot, command, gain=1.5)
    with pytest.raises(ValueError, match="margin"):
        JointPositionLimit(robot, command, margin=1.0)
    with pytest.raises(ValueError, match="max_acceleration"):
        AccelerationLimit(command, np.ones(4))
    with pytest.raises(ValueError, match="normal"):
        HalfSpaceLimit(robot, [(EE_FRAME, (0.0, 0.0, 0.0))], normal=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="distance"):
        KeepOutLimit(robot, BASE_FRAME, distance=0.0)
    with pytest.raises(ValueError, match="lower <= upper"):
        JointVelocityLimit(robot, command, v_lower=np.ones(8), v_upper=np.zeros(8))
