"""Batched forward kinematics and point Jacobians agree with Pinocchio's, robot by robot."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_transport.kinematics.batch_kinematics import BatchKinematics, BodyPoint
from hybrid_transport.kinematics.robot_model import BASE_FRAME, EE_FRAME, RobotModel


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_positions_and_jacobians_match_pinocchio(backend: str) -> None:
    robot = RobotModel()
    points = [BodyPoint(EE_FRAME), BodyPoint("hand_l_pad_link", (0.015, -0.006, 0.025)), BodyPoint(BASE_FRAME),
              BodyPoint("wrist_flex_link", (0.025, 0.075, 0.14))]
    kinematics = BatchKinematics(robot, points)
    rng = np.random.default_rng(0)
    q = np.array([robot.random_configuration(rng) for _ in range(25)])
    columns = np.arange(robot.nv)
    positions, linear, angular = kinematics.compute(q, columns, angular_of=range(len(points)), backend=backend)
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
    _, sub, _ = kinematics.compute(q, [3, 5], backend=backend)
    np.testing.assert_array_equal(sub, linear[..., [3, 5]])


def test_the_backends_agree_on_a_prismatic_chain_and_empty_selections() -> None:
    """The base's prismatic slides (identity rotations from the root), no angular points, no columns."""
    robot = RobotModel()
    kinematics = BatchKinematics(robot, [BodyPoint(BASE_FRAME), BodyPoint(EE_FRAME, (0.01, 0.02, 0.03))])
    q = np.array([robot.random_configuration(np.random.default_rng(k)) for k in range(5)])
    for columns in ([0, 1], [], list(range(robot.nv))):
        for a, b in zip(kinematics.compute(q, columns), kinematics.compute(q, columns, backend="compiled")):
            assert a.shape == b.shape
            np.testing.assert_allclose(b, a, rtol=0.0, atol=1e-12)
    with pytest.raises(ValueError, match="unknown backend"):
        kinematics.compute(q, [0], backend="fortran")


def test_unknown_frame_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown frame"):
        BatchKinematics(RobotModel(), [BodyPoint("no_such_frame")])
