"""An open-loop, analytic grasp-and-lift script for physics checks (tests, benchmark, demo).

It drives the robots' own actuators (integrated-velocity servos and the gripper motor)
towards joint targets computed in closed form for this arm with the hand pointing down:
with ``arm_flex = f`` and ``wrist_flex = -pi - f`` the end-effector sits at

    x = base_x + 0.141 + 0.345 sin(-f),    z = 0.340 + arm_lift + 0.345 cos(f) - 0.19

in the robot frame. It is independent of the kinematic layer and reads the simulator's
state directly, so it is no controller (controllers live in ``controllers/`` and see only
local observations); it exists to check that the physics admits the task.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hybrid_transport.sim.scene import Scene

ARM_FLEX = -1.4
FLEX_OFFSET_X = 0.141
UPPER_ARM = 0.345
LIFT_ORIGIN = 0.340
HAND_TO_EE = 0.19
ARM_LATERAL = 0.078  # arm_flex's sideways offset: the ee sits this far left of the base


def joint_targets(scene: Scene, robot_index: int, ee_world: np.ndarray) -> np.ndarray:
    """Robot joint targets (ROBOT_JOINTS order, fingers excluded) putting the hand-down ee at ``ee_world``."""
    robot = scene.robots[robot_index]
    rot, trans = robot.world_from_robot()
    local = rot.T @ (ee_world - trans)
    reach = FLEX_OFFSET_X + UPPER_ARM * math.sin(-ARM_FLEX)
    base_x = local[0] - reach
    base_y = local[1] - ARM_LATERAL
    lift = local[2] + HAND_TO_EE - LIFT_ORIGIN - UPPER_ARM * math.cos(ARM_FLEX)
    return np.array([base_x, base_y, 0.0, lift, ARM_FLEX, -math.pi - ARM_FLEX])



def drive(scene: Scene, model: mujoco.MjModel, data: mujoco.MjData, targets: list[np.ndarray],
          grip: float, seconds: float, gain: float = 3.0, record=None) -> None:
    """Step the physics for ``seconds`` while servoing each robot towards its 6 joint targets."""
    steps = int(round(seconds / model.opt.timestep))
    for _ in range(steps):
        for robot, target in zip(scene.robots, targets):
            setpoint = data.act[model.actuator_actadr[robot.velocity_actuators]]
            velocity = gain * (target - setpoint)
            lo, hi = model.actuator_ctrlrange[robot.velocity_actuators].T
            data.ctrl[robot.velocity_actuators] = np.clip(velocity, lo, hi)
            data.ctrl[robot.gripper_actuator] = grip
        mujoco.mj_step(model, data)
        if record is not None:
            record(model, data)


def grasp_and_lift(scene: Scene, model: mujoco.MjModel, data: mujoco.MjData, object_name: str,
                   grip: float = 0.75, lift_height: float = 0.3, record=None) -> None:
    """Approach both grasp points from above, close both grippers, lift by ``lift_height``."""
    grasp = scene.grasp_points_world(data, object_name)
    above = [joint_targets(scene, k, grasp[k] + (0, 0, 0.08)) for k in range(2)]
    at = [joint_targets(scene, k, grasp[k]) for k in range(2)]
    lifted = [joint_targets(scene, k, grasp[k] + (0, 0, lift_height)) for k in range(2)]
    drive(scene, model, data, above, grip=-1.0, seconds=2.5, record=record)
    drive(scene, model, data, at, grip=-1.0, seconds=1.5, record=record)
    drive(scene, model, data, at, grip=grip, seconds=0.8, record=record)
    drive(scene, model, data, lifted, grip=grip, seconds=3.0, record=record)

