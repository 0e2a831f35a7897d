"""Batched forward kinematics and point Jacobians agree with Pinocchio's, robot by robot."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_transport.kinematics.batch_kinematics import BatchKinematics, BodyPoint
from hybrid_transport.kinematics.robot_model import BASE_FRAME, EE_FRAME, RobotModel


def test_positions_and_jacobians_match_pinocchio() -> None:
    robot = RobotModel()
    points = [BodyPoint(EE_FRAME), BodyPoint("hand_l_pad_link", (0.015, -0.006, 0.025)), BodyPoint(BASE_FRAME),
              BodyPoint("wrist_flex_link", (0.025, 0.075, 0.14))]
    kinematics = BatchKinematics(robot, points)
    rng = np.random.default_rng(0)
    q = np.array([robot.random_configuration(rng) for _ in range(25)])
    columns = np.arange(robot.nv)
    positions, linear, angular = kinematics.compute(q, columns, angular_of=range(len(points)))
    for m in range(len(q)):
        robot.update(q[m])
        for i, point in enumerate(points):
            fid = robot.frame_id(point.frame)
            placement = robot.frame_placement(fid)
            p = placement.act(np.asarray(point.offset))
            J = robot.frame_jacobian(fid)
            lever = p - placement.translation
            J_point = J[:3] + np.cross(J[3:].T, lever).T  # v_p = v_f + w x (p - p_f)
            np.testing.assert_allclose(positions[m, i], p, atol=1e-12)
            np.testing.assert_allclose(linear[m, i], J_point, atol=1e-12)
            np.testing.assert_allclose(angular[m, i], J[3:], atol=1e-12)
    # a subset of columns is those columns
    _, sub, _ = kinematics.compute(q, [3, 5])
    np.testing.assert_array_equal(sub, linear[..., [3, 5]])


def test_unknown_frame_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown frame"):
        BatchKinematics(RobotModel(), [BodyPoint("no_such_frame")])
