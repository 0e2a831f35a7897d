"""The adaptive controller's decision rule on constructed observations: closing on air moves the grasp point
inward, landing on a top face moves it outward, a slip squeezes harder; and it stays within its budget."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from controllers.adaptive import AdaptiveOptions, AdaptiveRobot
from controllers.transport_plan import PlanParameters
from hybrid_transport.kinematics.robot_model import EE_FRAME, RobotModel
from hybrid_transport.sim.scene import HOME_QPOS
from hybrid_transport.task.observations import OBS_DIM, OBS_SLICES

DT = 0.05


@pytest.fixture()
def robot_model():
    return RobotModel()


def observation(robot: RobotModel, object_pos: np.ndarray, *, force: np.ndarray | None = None,
                arm: np.ndarray | None = None) -> np.ndarray:
    """A 27-D observation of a robot at ``arm`` (default: home) whose object lies level at ``object_pos`` (base
    frame), with the ternary ``force`` signal (default: none)."""
    q = np.zeros(robot.nq)
    q[3:6] = HOME_QPOS[3:6] if arm is None else arm
    q[6:8] = 0.03
    robot.update(q)
    ee = robot.frame_placement(robot.frame_id(EE_FRAME))
    obs = np.zeros(OBS_DIM)
    obs[OBS_SLICES["arm_joints"]] = q[3:6]
    obs[OBS_SLICES["object_pos_in_ee"]] = ee.rotation.T @ (np.asarray(object_pos) - ee.translation)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, ee.rotation.T.ravel())  # the object frame level, axes along the base frame's
    obs[OBS_SLICES["object_quat_in_ee"]] = quat
    if force is not None:
        obs[OBS_SLICES["force_ternary"]] = force
    return obs


def ee_position(robot: RobotModel) -> np.ndarray:
    q = np.zeros(robot.nq)
    q[3:6] = HOME_QPOS[3:6]
    robot.update(q)
    return robot.frame_placement(robot.frame_id(EE_FRAME)).translation.copy()


def adaptive(robot_model, **options) -> AdaptiveRobot:
    return AdaptiveRobot(robot_model, DT, PlanParameters(), AdaptiveOptions(**options))


def test_closing_on_air_moves_the_grasp_point_inward(robot_model):
    robot = adaptive(robot_model)
    robot.plan._enter("close")
    obs = observation(robot_model, ee_position(robot_model) + [0.2, 0.0, -0.01])  # nothing between the pads
    for _ in range(int(round(robot.plan.params.close_time / DT))):
        robot.plan._timer += DT  # the plan's own clock, which act() advances
        robot.observe(obs)
    assert robot.plan.phase == "approach" and robot.regrasps == 1
    assert robot.plan.params.grasp_offset[0] == pytest.approx(-0.25 + 0.06)  # the own end is at -x: inward
    assert robot.plan.params.approach_height == 0.0  # it slides in at the grasp height


def test_a_squeeze_felt_during_the_close_keeps_the_grasp(robot_model):
    robot = adaptive(robot_model)
    robot.plan._enter("close")
    object_pos = ee_position(robot_model) + [0.16, 0.0, -0.01]
    squeeze = np.zeros(6)
    squeeze[1] = 1.0  # the left pad's closing axis: pushed apart by something between the pads
    robot.observe(observation(robot_model, object_pos, force=squeeze))
    for _ in range(int(round(robot.plan.params.close_time / DT)) + 2):
        robot.plan._timer += DT
        robot.observe(observation(robot_model, object_pos))
    assert robot.plan.phase == "close" and robot.regrasps == 0


def test_landing_on_a_top_face_moves_the_grasp_point_outward(robot_model):
    robot = adaptive(robot_model)
    robot.plan._enter("descend")
    # the hand stays 0.035 m above its grasp point (object centre 0.16 m ahead, the point 0.008 above its centre)
    ee = ee_position(robot_model)
    obs = observation(robot_model, ee + [0.16, 0.0, -0.035 - 0.008])
    for _ in range(int(round(2 * robot.options.landing_time / DT)) + 1):
        robot.observe(obs)
    assert robot.plan.phase == "approach" and robot.regrasps == 1
    assert robot.plan.params.grasp_offset[0] == pytest.approx(-0.25 - 0.09)
    assert robot.plan.params.approach_height == robot.options.regrasp_height


def test_a_hand_still_coming_down_has_not_landed(robot_model):
    robot = adaptive(robot_model)
    robot.plan._enter("descend")
    object_pos = ee_position(robot_model) + [0.16, 0.0, -0.1]
    for k in range(20):  # the lift lowers the hand by 3 mm a step
        arm = HOME_QPOS[3:6] - [0.003 * k, 0.0, 0.0]
        robot.observe(observation(robot_model, object_pos, arm=arm))
    assert robot.plan.phase == "descend" and robot.regrasps == 0


def test_a_slip_during_the_carry_squeezes_harder_and_slows_down(robot_model):
    robot = adaptive(robot_model)
    robot.plan._enter("carry")
    ee = ee_position(robot_model)
    grip, speed = robot.plan.params.grip, robot.plan.params.carry_speed
    robot.observe(observation(robot_model, ee + [0.16, 0.0, -0.01]))  # the reference hold
    robot.observe(observation(robot_model, ee + [0.16, 0.0, -0.015]))  # 5 mm: within the tolerance
    assert robot.slips == 0 and robot.plan.params.grip == grip
    robot.observe(observation(robot_model, ee + [0.16, 0.0, -0.03]))  # 20 mm down in the hand: a slip
    assert robot.slips == 1
    assert robot.plan.params.grip == pytest.approx(min(1.0, grip + robot.options.slip_grip_step))
    assert robot.plan.params.carry_speed == min(speed, robot.options.gentle_speed)


def test_the_corrections_stop_after_max_regrasps_and_reset_with_the_episode(robot_model):
    robot = adaptive(robot_model, max_regrasps=2)
    obs = observation(robot_model, ee_position(robot_model) + [0.2, 0.0, -0.01])
    for _ in range(5):
        robot.plan._enter("close")
        robot.plan._timer = robot.plan.params.close_time
        robot.observe(obs)
    assert robot.regrasps == 2 and robot.plan.params.grasp_offset[0] == pytest.approx(-0.25 + 2 * 0.06)
    robot.reset()
    assert robot.regrasps == 0 and robot.plan.params == robot.base_plan
    assert robot.base_plan.grasp_offset[0] == -robot.options.start_offset
