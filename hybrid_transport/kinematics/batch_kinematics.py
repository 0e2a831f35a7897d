r"""Forward kinematics and point Jacobians of many configurations at once (no per-robot Python loop).

The safety filter runs for every robot of every environment at every control step; calling
Pinocchio once per robot costs a Python round trip each. This module evaluates the same
kinematic tree for a whole batch ``q`` ``(M, nq)`` with array arithmetic. It reads the tree
from the Pinocchio model (parents, joint placements, each joint's motion subspace), so it is
the model's kinematics, not a hand-derived copy; a test holds it to Pinocchio.

Supported joints: one-DoF revolute or prismatic joints about any constant axis (Pinocchio's
``RX/RY/RZ/PX/PY/PZ`` and the unaligned variants), which is every joint of the MJCF. For joint
``j`` with parent ``p``, placement :math:`(R_j^0, t_j^0)` in the parent and unit axis
:math:`a_j` (joint frame):

.. math::

    R_j = R_p R_j^0 \operatorname{Rot}(a_j, q_j),\ t_j = t_p + R_p t_j^0 \quad\text{(revolute)},
    \qquad R_j = R_p R_j^0,\ t_j = t_p + R_p (t_j^0 + R_j^0 a_j q_j) \quad\text{(prismatic)}

with Rodrigues' :math:`\operatorname{Rot}(a, q) = I + \sin q\,[a]_\times + (1 - \cos q)[a]_\times^2`.
A point :math:`x` fixed in joint ``j``'s frame is at :math:`p = t_j + R_j x`; its linear velocity
Jacobian (world axes, Pinocchio's ``LOCAL_WORLD_ALIGNED``) has, for each joint ``k`` on the
path from the root, the column :math:`w_k \times (p - t_k)` (revolute) or :math:`w_k`
(prismatic), with :math:`w_k = R_k a_k` the joint's world axis; the angular rows are
:math:`w_k` for revolute joints and zero otherwise.

Two evaluations of these formulas (:meth:`BatchKinematics.compute`'s ``backend``): ``"numpy"``,
array arithmetic over the batch, joint by joint; ``"compiled"``, the numba kernel
:func:`.kernels.batch_point_kinematics`, configuration by configuration, on the tree packed from
``BatchKinematics.tree_fields``. They agree to rounding (a test holds both to Pinocchio).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hybrid_transport.kinematics import kernels
from hybrid_transport.kinematics.robot_model import RobotModel

BACKENDS = ("numpy", "compiled")


@dataclass(frozen=True)
class BodyPoint:
    """A point fixed to a Pinocchio frame: ``offset`` in that frame's axes."""

    frame: str
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


class BatchKinematics:
    """Batched forward kinematics of a :class:`RobotModel`'s tree for a fixed set of points.

    Args:
        robot: the model (only its Pinocchio tree is read).
        points: the points whose positions and Jacobians :meth:`compute` returns, in order.

    Raises:
        ValueError: a joint that is not one-DoF revolute or prismatic, or an unknown frame.
    """

    def __init__(self, robot: RobotModel, points: list[BodyPoint]) -> None:
        model = robot.model
        self.nv = robot.nv
        self.num_joints = model.njoints - 1
        self._parents = [int(model.parents[j]) - 1 for j in range(1, model.njoints)]  # -1: the root
        self._R0 = np.array([model.jointPlacements[j].rotation for j in range(1, model.njoints)])
        self._t0 = np.array([model.jointPlacements[j].translation for j in range(1, model.njoints)])
        self._axis = np.zeros((self.num_joints, 3))
        self._revolute = np.zeros(self.num_joints, dtype=bool)
        self._v_index = np.zeros(self.num_joints, dtype=np.intp)
        q0 = np.zeros(model.nq)
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.nq != 1 or joint.nv != 1:
                raise ValueError(f"joint {model.names[j]!r} is not one-DoF; BatchKinematics supports 1-DoF joints only")
            data = joint.createData()
            joint.calc(data, q0)
            S = np.asarray(data.S).ravel()  # motion subspace [v; w] in the joint frame
            linear, angular = S[:3], S[3:]
            if np.linalg.norm(angular) > 0.0 and np.linalg.norm(linear) == 0.0:
                self._revolute[j - 1] = True
                self._axis[j - 1] = angular / np.linalg.norm(angular)
            elif np.linalg.norm(linear) > 0.0 and np.linalg.norm(angular) == 0.0:
                self._axis[j - 1] = linear / np.linalg.norm(linear)
            else:
                raise ValueError(f"joint {model.names[j]!r} is neither a pure revolute nor a pure prismatic joint")
            self._v_index[j - 1] = joint.idx_v
        # Rodrigues factors: [a]x and [a]x^2 per joint.
        ax = self._axis
        skew = np.zeros((self.num_joints, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -ax[:, 2], ax[:, 1], -ax[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = ax[:, 2], -ax[:, 1], ax[:, 0]
        self._skew, self._skew2 = skew, skew @ skew
        self._R0_identity = [bool(np.array_equal(R0, np.eye(3))) for R0 in self._R0]
        self._t0_nonzero = [bool(np.any(t0)) for t0 in self._t0]
        self._revolute_index = np.flatnonzero(self._revolute)
        self._revolute_slot = {int(j): k for k, j in enumerate(self._revolute_index)}
        self._joint_of_v = {int(v): j for j, v in enumerate(self._v_index)}

        # Points: owning joint, offset in the joint frame, and the joints on the path to the root.
        self.points = list(points)
        owner, offsets = [], []
        for point in self.points:
            frame = model.frames[robot.frame_id(point.frame)]
            owner.append(int(frame.parentJoint) - 1)
            offsets.append(frame.placement.act(np.asarray(point.offset, dtype=float)))
        self._owner = np.array(owner, dtype=np.intp)
        self._offset = np.array(offsets, dtype=float).reshape(len(self.points), 3)
        support = np.zeros((len(self.points), self.num_joints), dtype=bool)
        for i, j in enumerate(owner):
            while j >= 0:
                support[i, j] = True
                j = self._parents[j]
        self._support = support
        # Points grouped by owning joint: (joint, point indices, offsets as a (3, n) block).
        self._groups = [
            (j, np.flatnonzero(self._owner == j), self._offset[self._owner == j].T.copy())
            for j in sorted(set(owner))
        ]
        # R_j is the identity for a chain of prismatic joints from the root with identity placements.
        r_identity: list[bool] = []
        for j, p in enumerate(self._parents):
            r_identity.append((p < 0 or r_identity[p]) and self._R0_identity[j] and not self._revolute[j])
        self.tree_fields = (
            [self._R0, self._t0, self._axis, self._offset],
            [self._parents, self._revolute, self._R0_identity, self._t0_nonzero, r_identity, self._v_index,
             self._owner, self._support],
        )
        """The tree and the points as the kernels' ``TREE_*`` fields: ``(float fields, int fields)`` in order."""
        self._packed = kernels.pack(*self.tree_fields)

    def column_joints(self, columns: npt.ArrayLike) -> np.ndarray:
        """The joint (index into the tree) of each velocity index of ``columns``."""
        return np.array([self._joint_of_v[int(v)] for v in np.asarray(columns).tolist()], dtype=np.int64)

    def compute(
        self, q: npt.ArrayLike, columns: npt.ArrayLike, angular_of: npt.ArrayLike = (), backend: str = "numpy"
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``(M, P, 3)`` of the points at the configurations ``q`` ``(M, nq)``, and the
        Jacobian columns of the velocity indices ``columns`` ``(C,)``: linear ``(M, P, 3, C)`` for
        every point and angular ``(M, A, 3, C)`` for the points ``angular_of`` ``(A,)`` (world axes,
        Pinocchio's ``LOCAL_WORLD_ALIGNED``), evaluated by ``backend`` (:data:`BACKENDS`)."""
        q = np.asarray(q, dtype=float)
        if backend == "compiled":
            return kernels.batch_point_kinematics(
                np.ascontiguousarray(q), *self._packed, self.column_joints(columns),
                np.asarray(angular_of, dtype=np.int64).reshape(-1),
            )
        if backend != "numpy":
            raise ValueError(f"unknown backend {backend!r}; choose from {BACKENDS}")
        columns = np.asarray(columns, dtype=np.intp)
        M = q.shape[0]
        t: list[np.ndarray] = []
        qj = q[:, self._v_index]
        # Rot(a_j, q_j) for every revolute joint at once: I + sin q [a]x + (1 - cos q) [a]x^2.
        rev = self._revolute_index
        x = qj[:, rev, None, None]
        rot = np.eye(3) + np.sin(x) * self._skew[rev] + (1.0 - np.cos(x)) * self._skew2[rev]
        # None stands for an identity rotation (a chain of prismatic joints from the root): no product.
        R: list[np.ndarray | None] = []
        for j in range(self.num_joints):
            p = self._parents[j]
            R_par = None if p < 0 else R[p]
            t_par = np.zeros((M, 3)) if p < 0 else t[p]
            if R_par is None:
                R_pre = None if self._R0_identity[j] else np.broadcast_to(self._R0[j], (M, 3, 3))
                t_pre = t_par + self._t0[j] if self._t0_nonzero[j] else t_par
            else:
                R_pre = R_par if self._R0_identity[j] else R_par @ self._R0[j]
                t_pre = t_par + R_par @ self._t0[j] if self._t0_nonzero[j] else t_par
            if self._revolute[j]:
                turn = rot[:, self._revolute_slot[j]]
                R.append(turn if R_pre is None else R_pre @ turn)
                t.append(t_pre)
            else:
                R.append(R_pre)
                axis = self._axis[j] if R_pre is None else R_pre @ self._axis[j]
                t.append(t_pre + axis * qj[:, j, None])
        eye = np.broadcast_to(np.eye(3), (M, 3, 3))
        R = [eye if Rj is None else Rj for Rj in R]
        P = len(self.points)
        positions = np.empty((M, P, 3))
        for j, rows, offsets_T in self._groups:
            positions[:, rows] = t[j][:, None, :] + np.swapaxes(R[j] @ offsets_T, 1, 2)
        C = len(columns)
        # Filled column by column in (C, M, P, 3) (contiguous slices), returned as (M, P, 3, C) views.
        angular_of = np.asarray(angular_of, dtype=np.intp)
        linear = np.zeros((C, M, P, 3))
        angular = np.zeros((C, M, len(angular_of), 3))
        for c, v in enumerate(columns.tolist()):
            j = self._joint_of_v[v]
            on = self._support[:, j]
            if not on.any():
                continue
            w = R[j] @ self._axis[j]  # (M, 3) world axis
            if self._revolute[j]:
                # [w]x = R [a]x R^T; column = [w]x (p - t_j) for every point at once.
                W_T = R[j] @ self._skew[j].T @ np.swapaxes(R[j], 1, 2)
                np.matmul(positions - t[j][:, None, :], W_T, out=linear[c])
                angular[c] = w[:, None, :] * on[angular_of, None]
            else:
                linear[c] = w[:, None, :]
            if not on.all():
                linear[c][:, ~on] = 0.0
        linear = np.moveaxis(linear, 0, -1)
        angular = np.moveaxis(angular, 0, -1)
        return positions, linear, angular
