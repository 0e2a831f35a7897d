"""Scripted whole-body controller: the grasp-and-carry plan tracked by the differential-IK QP.

Each robot tracks its plan's end-effector target with the kinematic layer's whole-body QP
(:class:`~hybrid_transport.kinematics.qp.DifferentialIK`): a pose task (position target, hand
pointing down), a light posture task that keeps the arm near its working pose so the base takes
up the long motions, and the joint position, velocity and acceleration limits. The QP's command
``u`` (base vx, vy, arm rates) is divided by the action scale to give the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from controllers.base import RobotController, command_to_action
from controllers.local_view import LocalView, local_view
from controllers.transport_plan import WORKING_ARM_FLEX, PlanFollowingController, PlanFollowingRobot, PlanParameters
from hybrid_transport.config.schema import bounded, one_of
from hybrid_transport.kinematics import (
    AccelerationLimit,
    BaseFrameCommand,
    DifferentialIK,
    FramePoseTask,
    JointPositionLimit,
    JointVelocityLimit,
    PostureTask,
    QPStatus,
    RobotModel,
)
from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, SOLVERS
from hybrid_transport.kinematics.robot_model import EE_FRAME, VELOCITY_SCALE
from hybrid_transport.sim.scene import HOME_QPOS


def hand_down_rotation(robot: RobotModel) -> np.ndarray:
    """End-effector orientation with the hand pointing straight down (the home pose's)."""
    robot.update(HOME_QPOS)
    return robot.frame_placement(robot.frame_id(EE_FRAME)).rotation.copy()


@dataclass(frozen=True)
class ScriptedOptions:
    """Options of the ``scripted`` controller, as a scenario's ``[controller] options`` gives them."""

    #: share of the pose error the IK closes per control period (above 1 it overshoots)
    gain: float = field(default=0.12, metadata=bounded(0.0, 1.0, lo_open=True))
    orientation_weight: float = field(default=0.3, metadata=bounded(0.0, math.inf))
    posture_weight: float = field(default=1e-3, metadata=bounded(0.0, math.inf))
    #: per command component: m/s^2 for the base and lift, rad/s^2 for flex and wrist
    max_acceleration: tuple[float, ...] = field(
        default=(0.5, 0.5, 0.4, 2.5, 3.0), metadata=bounded(0.0, math.inf, lo_open=True, length=5)
    )
    respect_joint_limits: bool = True
    solver: str = field(default=DEFAULT_SOLVER, metadata=one_of(*SOLVERS))


class ScriptedRobot(PlanFollowingRobot):
    """One robot: plan -> end-effector target -> whole-body IK QP -> action.

    With ``respect_joint_limits=False`` the controller's own QP drops the joint position limits
    and relies on the safety filter for them, as a learned policy does.

    The pose task converges to approach and grasp targets with ``gain`` per control period (low
    enough that the base, under its acceleration limit, never overshoots); the carry phase's
    one-period displacements are scaled by ``1 / gain`` so they are achieved in one period
    (velocity feedforward) while orientation errors are still corrected gently.
    """

    def __init__(self, robot: RobotModel, dt: float, plan: PlanParameters, options: ScriptedOptions) -> None:
        super().__init__(robot, plan, dt, rate_limit_from_applied=options.respect_joint_limits)
        self.gain = options.gain
        self.command = BaseFrameCommand(robot)
        self.pose_task = FramePoseTask(
            robot, EE_FRAME, position_weight=1.0, orientation_weight=options.orientation_weight, gain=options.gain
        )
        posture_weights = np.zeros(robot.nv)
        posture_weights[robot.joint_index("arm_flex_joint")] = options.posture_weight
        posture_target = HOME_QPOS.copy()
        posture_target[robot.joint_index("arm_flex_joint")] = WORKING_ARM_FLEX
        posture = PostureTask(robot, weight=posture_weights, gain=0.2, target=posture_target)
        limits = [
            JointVelocityLimit(robot, self.command),
            AccelerationLimit(self.command, np.asarray(options.max_acceleration)),
        ]
        if options.respect_joint_limits:
            limits.insert(0, JointPositionLimit(robot, self.command))
        self.ik = DifferentialIK(robot, self.command, [self.pose_task, posture], limits, dt, solver=options.solver)
        self.hand_down = hand_down_rotation(robot)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_on(local_view(self.robot, obs))

    def act_on(self, view: LocalView) -> np.ndarray:
        """The action for the robot's view of its observation (:func:`~controllers.local_view.local_view`)."""
        step = self.plan.step(view)
        target = step.target
        if step.feedforward:
            # The pose task moves the frame by gain * (target - p) per period: scale the displacement
            # so that it is achieved in one period while orientation errors keep the gentle gain.
            ee = view.ee.translation
            target = ee + (target - ee) / self.gain
        self.pose_task.set_target(pin.SE3(self.hand_down, target))
        u_prev = self.command_before(view)
        result = self.ik.solve(view.q, u_prev)
        if result.status != QPStatus.SOLVED:
            self.failures += 1
        return command_to_action(result.u, step.grip, VELOCITY_SCALE)


class ScriptedController(PlanFollowingController):
    """Scripted whole-body IK for both robots of every environment; ``options`` are the class's ``Options``
    (:class:`ScriptedOptions`)."""

    name = "scripted"
    Options = ScriptedOptions

    def __init__(self, dt: float, plan: PlanParameters | None = None, **options) -> None:
        super().__init__(dt, plan)
        self.options = self.Options(**options)

    def make_robot_controller(self, agent: int) -> RobotController:
        return ScriptedRobot(self.robot_model, self.dt, self.plan, self.options)
