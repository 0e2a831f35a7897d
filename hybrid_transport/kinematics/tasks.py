r"""Cost terms of the differential-IK QP.

The QP's decision variable is the command ``u`` of a :class:`~.command_space.CommandSpace`
(``qdot = S(q) u``), held for one control period ``dt``. Every task here is a weighted
least-squares term on a residual that is affine in ``u``,

.. math::

    c(u) = \tfrac12 (A u - b)^T W (A u - b), \qquad W = \operatorname{diag}(w),

and contributes :math:`H \mathrel{+}= A^T W A`, :math:`g \mathrel{-}= A^T W b` to the QP
objective :math:`\tfrac12 u^T H u + g^T u` (the constant :math:`\tfrac12 b^T W b` is dropped).
Weights multiply *squared* residual components (mink's ``cost`` multiplies the residual
itself, so a mink cost ``c`` is a weight ``c**2`` here).

Residuals are velocities: a task that drives an error :math:`e(q)` to zero asks for the
first-order step :math:`\dot e\,dt = -\alpha\, e`, i.e. :math:`J_e u = -\alpha e / dt`, with
gain :math:`\alpha \in (0, 1]` (1 is dead-beat). Multiplying every residual by ``dt`` gives
mink's displacement form, so the minimiser is the same.

Tasks add into caller-owned buffers (:meth:`Task.compute_qp_objective`) so that assembling
the QP allocates nothing per call beyond small temporaries.
"""

from __future__ import annotations

import abc
import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hybrid_transport.kinematics.robot_model import BASE_JOINTS, LOCAL, LOCAL_WORLD_ALIGNED, RobotModel
from hybrid_transport.kinematics.state import KinematicState


def _weights(value: npt.ArrayLike, size: int, what: str) -> np.ndarray:
    """Broadcast a scalar or ``(size,)`` weight to ``(size,)``; weights must be >= 0 and finite."""
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full(size, float(array))
    if array.shape != (size,):
        raise ValueError(f"{what} must be a scalar or have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)) or np.any(array < 0.0):
        raise ValueError(f"{what} must be finite and >= 0, got {array}")
    return array


def _finite_vector(value: npt.ArrayLike, size: int, what: str) -> np.ndarray:
    """A copy of ``value`` as a finite ``(size,)`` array, or ValueError saying it must be ``what``."""
    array = np.array(value, dtype=float)
    if array.shape != (size,) or not np.all(np.isfinite(array)):
        raise ValueError(f"target must be {what}, got {value!r}")
    return array


def _gain(value: float) -> float:
    if not 0.0 < value <= 1.0:
        raise ValueError(f"gain must be in (0, 1], got {value}")
    return float(value)


def _add_least_squares(H: np.ndarray, g: np.ndarray, A: np.ndarray, w: np.ndarray, b: np.ndarray) -> None:
    r""":math:`H \mathrel{+}= A^T W A,\ g \mathrel{-}= A^T W b` for :math:`\tfrac12\|A u - b\|_W^2`."""
    AtW = A.T * w
    H += AtW @ A
    g -= AtW @ b


class Task(abc.ABC):
    """A cost term :math:`\\tfrac12 u^T H_t u + g_t^T u` of the QP."""

    @abc.abstractmethod
    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        """Add this task's Hessian and linear term at ``state`` into ``H`` ``(dim, dim)`` and ``g`` ``(dim,)``."""


class FramePoseTask(Task):
    r"""Drive a frame's pose :math:`T_{wb}(q)` to a target :math:`T_{wt}`.

    Error: :math:`e = \log_6(T_{tb})`, :math:`T_{tb} = T_{wt}^{-1} T_{wb}` (the body twist that
    takes the target to the frame, ``[linear; angular]`` in the frame's axes). Since
    :math:`T_{tb}` moves by right multiplication with :math:`\exp(\nu_b\,dt)`,
    :math:`\dot e = J_{\log}(T_{tb})\,\nu_b = J_{\log}(T_{tb})\,J_b(q) S(q)\,u` with
    :math:`J_b` the frame's body (``LOCAL``) Jacobian. Residual and cost:

    .. math::

        r(u) = J_{\log}(T_{tb}) J_b S u + \frac{\alpha}{dt} \log_6(T_{tb}), \qquad
        c = \tfrac12 r^T \operatorname{diag}(w_p, w_p, w_p, w_o, w_o, w_o)\, r

    (per-axis weights allowed). This is mink's ``FrameTask`` divided by ``dt``.
    """

    def __init__(
        self,
        robot: RobotModel,
        frame: str,
        position_weight: npt.ArrayLike = 1.0,
        orientation_weight: npt.ArrayLike = 1.0,
        gain: float = 1.0,
        target: pin.SE3 | None = None,
    ) -> None:
        self.frame_id = robot.frame_id(frame)
        self.weights = np.concatenate(
            [_weights(position_weight, 3, "position_weight"), _weights(orientation_weight, 3, "orientation_weight")]
        )
        self.gain = _gain(gain)
        self.target: pin.SE3 | None = None if target is None else target.copy()

    def set_target(self, target: pin.SE3) -> None:
        """Set the target world placement :math:`T_{wt}`."""
        self.target = target.copy()

    def error(self, state: KinematicState) -> np.ndarray:
        """:math:`\\log_6(T_{wt}^{-1} T_{wb})`, ``(6,)``."""
        if self.target is None:
            raise ValueError("FramePoseTask has no target; call set_target first")
        return pin.log6(self.target.actInv(state.frame_placement(self.frame_id))).vector

    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        if self.target is None:
            raise ValueError("FramePoseTask has no target; call set_target first")
        T_tb = self.target.actInv(state.frame_placement(self.frame_id))
        A = pin.Jlog6(T_tb) @ state.frame_jacobian(self.frame_id, LOCAL)
        b = (-self.gain / state.dt) * pin.log6(T_tb).vector
        _add_least_squares(H, g, A, self.weights, b)


class FramePositionTask(Task):
    r"""Drive a frame's origin :math:`p(q)` (world) to a target point :math:`p_t`.

    .. math::

        r(u) = J_p S u + \frac{\alpha}{dt} (p - p_t), \qquad c = \tfrac12 r^T \operatorname{diag}(w) r

    with :math:`J_p` the linear rows of the ``LOCAL_WORLD_ALIGNED`` frame Jacobian.
    """

    def __init__(
        self,
        robot: RobotModel,
        frame: str,
        weight: npt.ArrayLike = 1.0,
        gain: float = 1.0,
        target: npt.ArrayLike | None = None,
    ) -> None:
        self.frame_id = robot.frame_id(frame)
        self.weights = _weights(weight, 3, "weight")
        self.gain = _gain(gain)
        self.target: np.ndarray | None = None
        if target is not None:
            self.set_target(target)

    def set_target(self, target: npt.ArrayLike) -> None:
        """Set the target world position ``(3,)``."""
        self.target = _finite_vector(target, 3, "a finite (3,) point")

    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        if self.target is None:
            raise ValueError("FramePositionTask has no target; call set_target first")
        A = state.frame_jacobian(self.frame_id, LOCAL_WORLD_ALIGNED)[:3]
        p = state.frame_placement(self.frame_id).translation
        b = (-self.gain / state.dt) * (p - self.target)
        _add_least_squares(H, g, A, self.weights, b)


class BasePoseTask(Task):
    r"""Drive the planar base pose :math:`(x, y, \psi)` (joints ``base_x, base_y, base_yaw``) to a target.

    .. math::

        e = \big(x - x_t,\ y - y_t,\ \operatorname{wrap}(\psi - \psi_t)\big), \qquad
        r(u) = S_{base}(q)\, u + \frac{\alpha}{dt} e, \qquad c = \tfrac12 r^T \operatorname{diag}(w) r

    where :math:`S_{base}` are the three base rows of :math:`S(q)` and wrap maps to
    :math:`(-\pi, \pi]`. (In a command space without yaw rate the yaw row of ``S`` is zero and
    the yaw term only adds a constant.)
    """

    def __init__(
        self,
        robot: RobotModel,
        weight: npt.ArrayLike = 1.0,
        gain: float = 1.0,
        target: npt.ArrayLike | None = None,
    ) -> None:
        self.rows = np.array([robot.joint_index(name) for name in BASE_JOINTS])
        self.weights = _weights(weight, 3, "weight")
        self.gain = _gain(gain)
        self.target: np.ndarray | None = None
        if target is not None:
            self.set_target(target)

    def set_target(self, target: npt.ArrayLike) -> None:
        """Set the target ``(x, y, yaw)``."""
        self.target = _finite_vector(target, 3, "a finite (x, y, yaw)")

    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        if self.target is None:
            raise ValueError("BasePoseTask has no target; call set_target first")
        error = state.q[self.rows] - self.target
        error[2] = math.remainder(error[2], 2.0 * math.pi)
        _add_least_squares(H, g, state.S[self.rows], self.weights, (-self.gain / state.dt) * error)


class PostureTask(Task):
    r"""Drive the joint configuration toward a target posture :math:`q_t`.

    .. math::

        r(u) = S(q)\, u + \frac{\alpha}{dt} (q - q_t), \qquad c = \tfrac12 r^T \operatorname{diag}(w) r

    with one weight per joint (``(nv,)``; zero leaves a joint free). This is mink's
    ``PostureTask`` divided by ``dt``.
    """

    def __init__(
        self,
        robot: RobotModel,
        weight: npt.ArrayLike = 1.0,
        gain: float = 1.0,
        target: npt.ArrayLike | None = None,
    ) -> None:
        self.nq = robot.nq
        self.weights = _weights(weight, robot.nv, "weight")
        self.gain = _gain(gain)
        self.target: np.ndarray | None = None
        if target is not None:
            self.set_target(target)

    def set_target(self, target: npt.ArrayLike) -> None:
        """Set the target configuration ``(nq,)``."""
        q_t = np.asarray(target, dtype=float)
        if q_t.shape != (self.nq,) or not np.all(np.isfinite(q_t)):
            raise ValueError(f"target must be a finite ({self.nq},) configuration, got {target!r}")
        self.target = q_t.copy()

    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        if self.target is None:
            raise ValueError("PostureTask has no target; call set_target first")
        b = (-self.gain / state.dt) * (state.q - self.target)
        _add_least_squares(H, g, state.S, self.weights, b)


class ReferenceTrackingTask(Task):
    r"""Track a command reference :math:`u_{ref}` in both joint space and end-effector twist.

    The reference implies the frame twist :math:`\nu_{ref} = J_u(q)\,u_{ref}` with
    :math:`J_u = J S` (``LOCAL_WORLD_ALIGNED``: the frame origin's linear velocity and the
    angular velocity, world axes). The cost keeps that twist and the reference itself:

    .. math::

        c(u) = \tfrac12 \|J_u (u - u_{ref})\|^2_{W_\nu} + \tfrac12 \|u - u_{ref}\|^2_{W_u}
             = \tfrac12 (u - u_{ref})^T H_t (u - u_{ref}),
        \qquad H_t = J_u^T W_\nu J_u + W_u,

    so :math:`H \mathrel{+}= H_t` and :math:`g \mathrel{-}= H_t u_{ref}`. With ``W_u > 0``,
    :math:`H_t` is positive definite and the unconstrained minimiser is exactly
    :math:`u_{ref}`: the task changes nothing until a limit is active. When one joint
    saturates, the twist term makes the other joints (base included) take over its share of
    the end-effector motion, as far as the remaining freedom and ``W_u`` allow.
    """

    def __init__(
        self,
        robot: RobotModel,
        dim: int,
        frame: str,
        twist_weight: npt.ArrayLike = 1.0,
        joint_weight: npt.ArrayLike = 0.01,
    ) -> None:
        self.frame_id = robot.frame_id(frame)
        self.twist_weights = _weights(twist_weight, 6, "twist_weight")
        self.joint_weights = _weights(joint_weight, dim, "joint_weight")
        self.reference = np.zeros(dim)
        self._H = np.empty((dim, dim))
        self._H_diagonal = self._H.reshape(-1)[:: dim + 1]

    def set_reference(self, u_ref: np.ndarray) -> None:
        """Set :math:`u_{ref}` ``(dim,)`` (copied; not validated here, the safety filter validates)."""
        self.reference[:] = u_ref

    def hessian(self, state: KinematicState) -> np.ndarray:
        """:math:`H_t = J_u^T W_\\nu J_u + W_u` at ``state`` (an internal buffer)."""
        J = state.frame_jacobian(self.frame_id, LOCAL_WORLD_ALIGNED)
        np.matmul(J.T * self.twist_weights, J, out=self._H)
        self._H_diagonal += self.joint_weights
        return self._H

    def compute_qp_objective(self, state: KinematicState, H: np.ndarray, g: np.ndarray) -> None:
        H_t = self.hessian(state)
        H += H_t
        g -= H_t @ self.reference
