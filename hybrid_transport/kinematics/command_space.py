"""The QP's decision variable ``u`` and its map to joint velocities, ``qdot = S(q) u``.

Every task and limit of this package is written in terms of a command space: the
differential-IK QP optimizes ``u`` (``dim`` entries), the robot moves with
``qdot = S(q) u`` (``nv`` entries), and a frame Jacobian in command space is
``J_u(q) = J(q) S(q)``.

The columns of every ``S`` here are orthonormal (``S^T S = I``), so ``S^T`` maps a joint
velocity back to the command that produces it.

Joints relate to commands in one of three ways, fixed at construction (limits use this to
turn joint-space bounds into cheap command bounds where they can):

* direct: joint ``j`` moves with exactly one command ``k`` (``S[j] = e_k`` and column ``k``
  of ``S`` is ``e_j``); a bound on ``qdot_j`` is a bound on ``u_k``;
* mixed: row ``S[j]`` depends on ``q`` or mixes commands (the base's world-frame slides
  under a base-frame command); a bound on ``qdot_j`` is a general inequality row;
* unactuated: ``S[j] = 0``; the command never moves joint ``j``.
"""

from __future__ import annotations

import abc
import math

import numpy as np

from hybrid_transport.kinematics.robot_model import ARM_JOINTS, BASE_JOINTS, RobotModel


class CommandSpace(abc.ABC):
    """A decision variable ``u`` with ``qdot = S(q) u``.

    Attributes:
        dim: size of ``u``.
        names: one name per command component.
        command_of_joint: ``(nv,)`` int; ``k`` where joint ``j`` is direct, ``-1`` otherwise.
        mixed_joints: ``(r,)`` int; joints whose ``S`` row is not a constant unit row.
    """

    dim: int
    names: tuple[str, ...]
    command_of_joint: np.ndarray
    mixed_joints: np.ndarray

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self._S = np.zeros((robot.nv, self.dim))

    @abc.abstractmethod
    def selection(self, q: np.ndarray) -> np.ndarray:
        """Return ``S(q)``, shape ``(nv, dim)``; an internal buffer, overwritten by the next call."""

    def joint_velocity(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``qdot = S(q) u``."""
        return self.selection(q) @ u

    def clip_to_joint_velocity_limits(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        r"""Clip a command so that the joint velocities it produces are within their limits.

        .. math::  u_c = S^T \operatorname{clip}(S u, \dot q_{min}, \dot q_{max})

        Exact for direct joints; for mixed joints (the base) it clips the world-frame slide
        velocities that the actuators receive, then maps them back.
        """
        S = self.selection(q)
        qdot = np.clip(S @ u, self.robot.v_lower, self.robot.v_upper)
        return S.T @ qdot

    def _classify_joints(self) -> None:
        """Derive ``command_of_joint`` and ``mixed_joints`` from a generic ``S``."""
        rng = np.random.default_rng(0)
        samples = [self.selection(self.robot.random_configuration(rng)).copy() for _ in range(3)]
        command_of_joint = np.full(self.robot.nv, -1, dtype=np.intp)
        mixed: list[int] = []
        for j in range(self.robot.nv):
            rows = np.array([S[j] for S in samples])
            if not np.any(rows):
                continue
            nonzero = np.flatnonzero(rows[0])
            constant = np.all(rows == rows[0])
            if constant and len(nonzero) == 1 and rows[0, nonzero[0]] == 1.0:
                k = int(nonzero[0])
                column = samples[0][:, k]
                if np.count_nonzero(column) == 1:
                    command_of_joint[j] = k
                    continue
            mixed.append(j)
        self.command_of_joint = command_of_joint
        self.command_of_joint.setflags(write=False)
        self.mixed_joints = np.array(mixed, dtype=np.intp)
        self.mixed_joints.setflags(write=False)


class JointVelocityCommand(CommandSpace):
    """``u = qdot``: every joint, the base as world-frame slides (``S = I``)."""

    def __init__(self, robot: RobotModel) -> None:
        self.dim = robot.nv
        self.names = robot.joint_names
        super().__init__(robot)
        self._S[:] = np.eye(robot.nv)
        self._S.setflags(write=False)
        self._classify_joints()

    def selection(self, q: np.ndarray) -> np.ndarray:
        return self._S


class BaseFrameCommand(CommandSpace):
    r"""The safety filter's 5-D command ``u = [v_x, v_y, \dot q_{lift}, \dot q_{flex}, \dot q_{wrist}]``.

    ``(v_x, v_y)`` is the base's planar velocity in its own frame (rotated by ``base_yaw``);
    base yaw rate and fingers are not commanded (the paper's action has no yaw; the gripper
    torque bypasses the QP):

    .. math::

        \dot q_{base\,x} = \cos\psi\, v_x - \sin\psi\, v_y, \quad
        \dot q_{base\,y} = \sin\psi\, v_x + \cos\psi\, v_y, \quad
        \dot q_{yaw} = 0, \quad \dot q_{arm} = u_{2:5}, \quad \dot q_{fingers} = 0

    with :math:`\psi = q_{base\_yaw}`.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.dim = 5
        self.names = ("base_vx", "base_vy") + ARM_JOINTS
        super().__init__(robot)
        self._ix = robot.joint_index(BASE_JOINTS[0])
        self._iy = robot.joint_index(BASE_JOINTS[1])
        self._iyaw = robot.joint_index(BASE_JOINTS[2])
        for k, name in enumerate(ARM_JOINTS):
            self._S[robot.joint_index(name), 2 + k] = 1.0
        self._yaw = math.nan
        self._classify_joints()

    def selection(self, q: np.ndarray) -> np.ndarray:
        yaw = float(q[self._iyaw])
        if yaw != self._yaw:
            c, s = math.cos(yaw), math.sin(yaw)
            S = self._S
            S[self._ix, 0] = c
            S[self._ix, 1] = -s
            S[self._iy, 0] = s
            S[self._iy, 1] = c
            self._yaw = yaw
        return self._S
