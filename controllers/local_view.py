"""What one robot can reconstruct of the scene from its own 27-D observation.

Every quantity is expressed in the robot's own base frame. The robot knows its arm joints, so
Pinocchio's forward kinematics (base joints at zero) gives its end-effector pose in that frame;
the observed object pose relative to the end-effector then places the object, and the goal vector
is already in the base frame. Nothing here reads the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hybrid_transport.kinematics.robot_model import EE_FRAME, RobotModel
from hybrid_transport.sim.quaternions import quat_to_matrix
from hybrid_transport.task.observations import OBS_SLICES

#: finger opening used for the configuration the controllers reason with (the fingers are outside the QP)
NOMINAL_FINGER = 0.03
#: the ternary force signal's components on the left and the right pad's closing axes (their y)
_LEFT_CLOSING = OBS_SLICES["force_ternary"].start + 1
_RIGHT_CLOSING = OBS_SLICES["force_ternary"].start + 4


@dataclass(frozen=True)
class LocalView:
    q: np.ndarray  # (8,) the robot's configuration in its base frame (base joints zero)
    ee: pin.SE3  # end-effector placement in the base frame
    object_pos: np.ndarray  # (3,) object origin in the base frame
    object_rot: np.ndarray  # (3, 3) object frame (turned to face this robot) in the base frame
    goal_vector: np.ndarray  # (3,) goal minus object, base frame
    fingers_closed: np.ndarray  # (2,) bool
    prev_action: np.ndarray  # (6,)

    def object_point(self, local: np.ndarray) -> np.ndarray:
        """A point given in the (turned) object frame, in the base frame."""
        return self.object_pos + self.object_rot @ local


def local_view(robot: RobotModel, obs: np.ndarray) -> LocalView:
    """Reconstruct the robot's view from its observation (27,)."""
    obs = np.asarray(obs, dtype=float)
    q = np.zeros(robot.nq)
    q[3:6] = obs[OBS_SLICES["arm_joints"]]
    q[6:8] = NOMINAL_FINGER
    robot.update(q)
    ee = robot.frame_placement(robot.frame_id(EE_FRAME)).copy()
    rel_pos = obs[OBS_SLICES["object_pos_in_ee"]]
    rel_quat = obs[OBS_SLICES["object_quat_in_ee"]]
    rel_rot = quat_to_matrix(rel_quat / np.linalg.norm(rel_quat))
    return LocalView(
        q=q,
        ee=ee,
        object_pos=ee.translation + ee.rotation @ rel_pos,
        object_rot=ee.rotation @ rel_rot,
        goal_vector=obs[OBS_SLICES["goal_vector"]].copy(),
        fingers_closed=obs[OBS_SLICES["fingers_closed"]] > 0.5,
        prev_action=obs[OBS_SLICES["prev_action"]].copy(),
    )


def squeeze_felt(obs: np.ndarray) -> bool:
    """Whether something between the pads pushed them apart at this step: the ternary force signal
    (:func:`hybrid_transport.task.observations.ternary_force`) rises across the pads, +1 on the left pad's closing
    axis or -1 on the right one's. Fingers that close on air feel no such event."""
    return bool(obs[_LEFT_CLOSING] > 0 or obs[_RIGHT_CLOSING] < 0)
