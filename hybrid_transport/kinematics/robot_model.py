"""Pinocchio model of one HSR-like robot, built from the same MJCF that MuJoCo simulates.

The configuration ``q`` and the velocity ``qdot`` are both 8-D (every joint of the MJCF is a
one-DoF slide or hinge, so ``nq == nv``), in the MJCF's joint order::

    base_x, base_y, base_yaw, arm_lift_joint, arm_flex_joint, wrist_flex_joint,
    hand_l_finger_joint, hand_r_finger_joint

Limits come from the MJCF: joint position limits from each joint's ``range`` (Pinocchio's
parser stores them as ``lowerPositionLimit`` / ``upperPositionLimit``; unlimited joints get
``-inf`` / ``+inf``), joint velocity limits from the ``ctrlrange`` of the velocity actuator
driving the joint (``intvelocity`` or ``velocity``; a joint without one, e.g. the fingers,
which a torque motor drives, has an infinite velocity limit).

Frame Jacobians are those of Pinocchio's ``getFrameJacobian`` after ``computeJointJacobians``:
with ``LOCAL_WORLD_ALIGNED`` the rows are ``[v; w]``, the linear velocity of the frame's
origin and the angular velocity, both in world axes, which is what MuJoCo's ``mj_jacSite``
returns as ``(jacp, jacr)``; with ``LOCAL`` both are expressed in the frame's own axes (the
body twist).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from hybrid_transport.paths import robot_mjcf_path

#: Frames every controller of this project uses (MJCF sites, Pinocchio operational frames).
EE_FRAME = "ee_site"
LEFT_FINGERTIP_FRAME = "hand_l_fingertip_site"
RIGHT_FINGERTIP_FRAME = "hand_r_fingertip_site"
BASE_FRAME = "base_site"

#: Joint names, in configuration order, that this package relies on.
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("arm_lift_joint", "arm_flex_joint", "wrist_flex_joint")
FINGER_JOINTS = ("hand_l_finger_joint", "hand_r_finger_joint")

#: Size of one robot's action: the five base/arm velocity references (base v_x, v_y in the base frame, arm_lift,
#: arm_flex and wrist_flex rates), each in [-1, 1] and scaled by :data:`VELOCITY_SCALE`, then the gripper command.
ACT_DIM = 6
#: Velocity reference scale of the five base/arm action components (m/s, m/s, m/s, rad/s, rad/s): the
#: ``ctrlrange`` of the robot's velocity actuators in the MJCF.
VELOCITY_SCALE = np.array([0.22, 0.22, 0.2, 1.2, 1.5])

LOCAL = pin.ReferenceFrame.LOCAL
LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _velocity_limits_from_actuators(mj_model: mujoco.MjModel) -> dict[str, tuple[float, float]]:
    """Map joint name -> (min, max) velocity, from the ctrlrange of its velocity actuator.

    A velocity actuator is MuJoCo's ``intvelocity`` (integrator dynamics, affine bias) or
    ``velocity`` (no dynamics, bias ``-kv * qdot`` only): in both, ``ctrl`` is a joint velocity.
    Other actuators (motors, position servos) say nothing about velocity and are skipped.
    """
    limits: dict[str, tuple[float, float]] = {}
    for a in range(mj_model.nu):
        if mj_model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        if not mj_model.actuator_ctrllimited[a]:
            continue
        dyn = mj_model.actuator_dyntype[a]
        bias = mj_model.actuator_biasprm[a]
        is_intvelocity = (
            dyn == mujoco.mjtDyn.mjDYN_INTEGRATOR
            and mj_model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
        )
        is_velocity = (
            dyn == mujoco.mjtDyn.mjDYN_NONE
            and mj_model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
            and bias[1] == 0.0
            and bias[2] < 0.0
        )
        if not (is_intvelocity or is_velocity):
            continue
        joint_name = mj_model.joint(int(mj_model.actuator_trnid[a, 0])).name
        lo, hi = mj_model.actuator_ctrlrange[a]
        limits[joint_name] = (float(lo), float(hi))
    return limits


class RobotModel:
    """Kinematics of one robot: forward kinematics, frame Jacobians and joint limits.

    One instance owns one ``pinocchio.Data``; :meth:`update` must be called with the current
    configuration before reading placements or Jacobians (they describe the last ``q`` given).

    Attributes:
        model: the Pinocchio model.
        data: its workspace.
        nq, nv: configuration and velocity sizes (both 8 for the HSR-like robot).
        joint_names: joint names in configuration order.
        q_lower, q_upper: joint position limits, ``(nq,)``; ``-inf`` / ``+inf`` where unlimited.
        v_lower, v_upper: joint velocity limits, ``(nv,)``; ``-inf`` / ``+inf`` where unlimited.
    """

    def __init__(self, mjcf_path: str | Path | None = None) -> None:
        path = Path(mjcf_path) if mjcf_path is not None else robot_mjcf_path()
        if not path.is_file():
            raise ValueError(f"robot MJCF not found: {path}")
        self.mjcf_path = path
        self.model: pin.Model = pin.buildModelFromMJCF(str(path))
        self.data: pin.Data = self.model.createData()
        self.nq: int = self.model.nq
        self.nv: int = self.model.nv
        if self.nq != self.nv:
            raise ValueError(
                f"{path}: expected only one-DoF slide/hinge joints (nq == nv), got nq={self.nq}, nv={self.nv}"
            )
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.q_lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.q_upper = np.array(self.model.upperPositionLimit, dtype=float)

        mj_model = mujoco.MjModel.from_xml_path(str(path))
        self.v_lower = np.full(self.nv, -np.inf)
        self.v_upper = np.full(self.nv, np.inf)
        for name, (lo, hi) in _velocity_limits_from_actuators(mj_model).items():
            index = self.joint_index(name)
            self.v_lower[index] = lo
            self.v_upper[index] = hi
        for array in (self.q_lower, self.q_upper, self.v_lower, self.v_upper):
            array.setflags(write=False)
        self._frame_ids: dict[str, int] = {}

    # ----------------------------------------------------------------------------- indices
    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in ``q`` and ``qdot``."""
        if not self.model.existJointName(name):
            raise ValueError(f"unknown joint {name!r}; joints are {self.joint_names}")
        return int(self.model.joints[self.model.getJointId(name)].idx_q)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of ``name`` (an MJCF site, body or joint name)."""
        fid = self._frame_ids.get(name)
        if fid is None:
            if not self.model.existFrame(name):
                names = [f.name for f in self.model.frames]
                raise ValueError(f"unknown frame {name!r}; frames are {names}")
            fid = int(self.model.getFrameId(name))
            self._frame_ids[name] = fid
        return fid

    # ------------------------------------------------------------------------- kinematics
    def update(self, q: np.ndarray) -> None:
        """Compute joint placements, joint Jacobians and frame placements at ``q``.

        One ``pinocchio.computeJointJacobians`` (which runs forward kinematics) plus
        ``updateFramePlacements``; every frame query below then reads these results.
        """
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement ``T_wf`` of a frame at the last :meth:`update` (a live reference)."""
        return self.data.oMf[frame_id]

    def frame_position(self, frame_id: int) -> np.ndarray:
        """World position of a frame's origin at the last :meth:`update`, ``(3,)`` copy."""
        return self.data.oMf[frame_id].translation.copy()

    def frame_jacobian(
        self, frame_id: int, reference: pin.ReferenceFrame = LOCAL_WORLD_ALIGNED
    ) -> np.ndarray:
        """Frame Jacobian ``(6, nv)`` at the last :meth:`update`, rows ``[linear; angular]``."""
        return pin.getFrameJacobian(self.model, self.data, frame_id, reference)

    # ---------------------------------------------------------------------------- helpers
    def random_configuration(
        self, rng: np.random.Generator, base_extent: float = 1.0, margin: float = 0.0
    ) -> np.ndarray:
        """A uniformly random ``q`` inside the joint limits (shrunk by ``margin``).

        Unlimited joints are drawn from ``[-base_extent, base_extent]`` (base x, y) and
        ``[-pi, pi]`` (hinges such as base yaw).
        """
        lower = self.q_lower.copy()
        upper = self.q_upper.copy()
        for j in range(self.nq):
            if not np.isfinite(lower[j]) or not np.isfinite(upper[j]):
                is_hinge = self.model.joints[j + 1].shortname().startswith("JointModelR")
                extent = np.pi if is_hinge else base_extent
                lower[j], upper[j] = -extent, extent
        if np.any(upper - lower < 2.0 * margin):
            raise ValueError(f"margin {margin} leaves an empty range for some joint")
        return rng.uniform(lower + margin, upper - margin)
