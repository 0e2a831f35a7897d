"""What tasks and limits read when they build their part of the QP: ``q``, ``S(q)``, ``dt``,
the previous command, and frame placements / command-space Jacobians at ``q``.

Forward kinematics runs lazily: a QP whose limits only need ``q`` (joint limits) and whose
reference already satisfies them never pays for it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hybrid_transport.kinematics.command_space import CommandSpace
from hybrid_transport.kinematics.robot_model import LOCAL_WORLD_ALIGNED, RobotModel


class KinematicState:
    """The robot at one configuration, seen from one command space.

    Attributes:
        robot: the robot model (its ``data`` is updated on demand).
        command: the command space (``u`` and ``S``).
        dt: control period in seconds (the QP's ``u`` is held for ``dt``).
        q: the configuration of the last :meth:`update`.
        S: ``S(q)``, ``(nv, dim)``.
        u_prev: the previous command ``(dim,)``, or ``None`` when there is none (first step).
        q_limits: the configuration the joint position limits read: the actuators' position
            targets where the caller has them (a velocity servo integrates its command exactly
            into its target, so braking-aware bounds on the target are exactly viable, while the
            measured joint lags or overshoots it), else ``q``.
    """

    def __init__(self, robot: RobotModel, command: CommandSpace, dt: float) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.robot = robot
        self.command = command
        self.dt = float(dt)
        self.q = np.zeros(robot.nq)
        self.S = command.selection(self.q)
        self.u_prev: np.ndarray | None = None
        self.q_limits = self.q
        self._kinematics_current = False
        self._jacobians: dict[tuple[int, pin.ReferenceFrame], np.ndarray] = {}
        self._jacobians_current: set[tuple[int, pin.ReferenceFrame]] = set()

    def update(self, q: np.ndarray, u_prev: np.ndarray | None = None, q_limits: np.ndarray | None = None) -> None:
        """Point the state at configuration ``q`` (copied), previous command ``u_prev`` and the
        configuration the position limits read (``q_limits``, default ``q``)."""
        self.q[:] = q
        self.S = self.command.selection(self.q)
        self.u_prev = u_prev
        self.q_limits = self.q if q_limits is None else np.asarray(q_limits, dtype=float)
        self._kinematics_current = False
        self._jacobians_current.clear()

    def _ensure_kinematics(self) -> None:
        if not self._kinematics_current:
            self.robot.update(self.q)
            self._kinematics_current = True

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement of a frame at ``q`` (a live reference into ``robot.data``)."""
        self._ensure_kinematics()
        return self.robot.frame_placement(frame_id)

    def frame_jacobian(
        self, frame_id: int, reference: pin.ReferenceFrame = LOCAL_WORLD_ALIGNED
    ) -> np.ndarray:
        """Command-space frame Jacobian ``J(q) S(q)``, ``(6, dim)``, rows ``[linear; angular]``.

        Computed once per :meth:`update` and frame; the returned buffer is overwritten by the
        next update, so copy it to keep it.
        """
        key = (frame_id, reference)
        buffer = self._jacobians.get(key)
        if buffer is None:
            buffer = np.empty((6, self.command.dim))
            self._jacobians[key] = buffer
        elif key in self._jacobians_current:
            return buffer
        self._ensure_kinematics()
        np.matmul(self.robot.frame_jacobian(frame_id, reference), self.S, out=buffer)
        self._jacobians_current.add(key)
        return buffer
