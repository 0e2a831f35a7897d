r"""Constraints of the differential-IK QP.

A limit constrains the command ``u`` (held for one control period ``dt``, ``qdot = S(q) u``)
in one or both of two forms, written into caller-owned buffers:

* bounds :math:`l \le u \le h_u` (:meth:`Limit.compute_qp_bounds` tightens ``lower`` /
  ``upper`` in place: ``lower = max(lower, l)``, ``upper = min(upper, h_u)``), for
  constraints on single command components; the cheapest form for every QP solver;
* general rows :math:`G u \le h` (:meth:`Limit.compute_qp_inequalities` fills exactly
  ``num_rows`` rows), for everything else. A limit that is inactive at a given call writes
  zero rows with ``h = UNBOUNDED``, so the QP's sparsity pattern never changes.

``UNBOUNDED`` (1e9) stands for "no bound": every solver takes it as a finite number that is
never active, which avoids the solvers' different treatments of ``inf``.

A bound on the joint velocity :math:`\dot q_j = S_j(q) u` becomes a bound on :math:`u_k`
when joint ``j`` is *direct* (``S_j = e_k^T``), and two rows :math:`\pm S_j(q) u` otherwise
(see :mod:`.command_space`); joints the command never moves are skipped.
"""

from __future__ import annotations

import abc
import math

import numpy as np
import numpy.typing as npt

from hybrid_transport.kinematics.command_space import CommandSpace
from hybrid_transport.kinematics.robot_model import LOCAL_WORLD_ALIGNED, RobotModel
from hybrid_transport.kinematics.state import KinematicState

#: Stand-in for an infinite bound (m/s, rad/s): finite for every solver, never active.
UNBOUNDED = 1e9


def _as_index(indices: np.ndarray) -> slice | np.ndarray:
    """A slice where ``indices`` are consecutive (a view, no fancy-indexing copy), else the array."""
    indices = np.asarray(indices, dtype=np.intp)
    if len(indices) > 0 and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


def _finite_or_unbounded(values: np.ndarray) -> np.ndarray:
    return np.clip(np.nan_to_num(values, nan=UNBOUNDED, posinf=UNBOUNDED, neginf=-UNBOUNDED), -UNBOUNDED, UNBOUNDED)


def braking_velocity_bounds(
    q: float,
    q_min: float,
    q_max: float,
    gain_over_dt: float,
    a_dt: float,
    scale: float,
    return_velocity: float = math.inf,
) -> tuple[float, float]:
    r"""The velocity bounds :math:`(-\beta(q - q_{min}),\ \beta(q_{max} - q))` of
    :class:`JointPositionLimit` for one joint (scalar arithmetic: no numpy overhead).

    Args:
        q, q_min, q_max: the joint position and its (margin-adjusted) limits.
        gain_over_dt: :math:`\alpha / dt`.
        a_dt: :math:`a\,dt`, the velocity the joint may shed in one step (``inf``: no deceleration limit).
        scale: :math:`2\alpha / (a\,dt^2)`.
        return_velocity: cap on the return speed demanded past a limit (``inf``: none).
    """
    up = q_max - q
    if up < 0.0:
        upper = max(gain_over_dt * up, -return_velocity)
    elif a_dt == math.inf:
        upper = gain_over_dt * up
    else:
        upper = a_dt * (math.sqrt(1.0 + scale * up) - 1.0)
    down = q - q_min
    if down < 0.0:
        lower = min(-gain_over_dt * down, return_velocity)
    elif a_dt == math.inf:
        lower = -gain_over_dt * down
    else:
        lower = a_dt * (1.0 - math.sqrt(1.0 + scale * down))
    return lower, upper


class Limit(abc.ABC):
    """A constraint on ``u``: command bounds, ``num_rows`` general rows, or both."""

    #: Number of rows this limit writes in ``G u <= h``.
    num_rows: int = 0
    #: A yielding limit is applied after all others and gives way to their bounds.
    yielding: bool = False

    def compute_qp_bounds(self, state: KinematicState, lower: np.ndarray, upper: np.ndarray) -> None:
        """Tighten the command bounds ``lower <= u <= upper`` (``(dim,)`` each) in place."""

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        """Fill this limit's ``num_rows`` rows of ``G u <= h`` (``G``: ``(num_rows, dim)``)."""


class _JointSpaceBox:
    """Bounds on joint velocities ``qdot = S u``, split into command bounds and rows.

    For direct joints, ``lower_q[j] <= qdot_j <= upper_q[j]`` is ``lower_q[j] <= u_k <= upper_q[j]``;
    for the ``mixed`` joints it is the row pair ``S_j u <= upper_q[j]``, ``-S_j u <= -lower_q[j]``.
    """

    def __init__(self, command: CommandSpace, joints: np.ndarray) -> None:
        joints = np.asarray(joints, dtype=np.intp)
        direct = joints[command.command_of_joint[joints] >= 0]
        self.direct_joints = direct
        self.direct_commands = command.command_of_joint[direct]
        mixed_set = set(command.mixed_joints.tolist())
        self.mixed_joints = np.array([j for j in joints if j in mixed_set], dtype=np.intp)
        self.num_rows = 2 * len(self.mixed_joints)
        self._mixed_index = _as_index(self.mixed_joints)

    def write_rows(self, S: np.ndarray, lower_mixed: np.ndarray, upper_mixed: np.ndarray, G: np.ndarray, h: np.ndarray) -> None:
        r = len(self.mixed_joints)
        rows = S[self._mixed_index]
        G[:r] = rows
        np.negative(rows, out=G[r:])
        h[:r] = upper_mixed
        np.negative(lower_mixed, out=h[r:])


class JointVelocityLimit(Limit):
    r"""Joint velocity limits :math:`\dot q_{min} \le S(q) u \le \dot q_{max}`.

    Defaults to the robot's actuator ranges (MJCF ``ctrlrange``). Joints with infinite limits
    on both sides, and joints the command never moves, add nothing. Direct joints become
    command bounds; mixed joints (the base's world-frame slides under a base-frame command)
    become two rows each, so the world-frame velocity each actuator receives stays in range.
    """

    def __init__(
        self,
        robot: RobotModel,
        command: CommandSpace,
        v_lower: npt.ArrayLike | None = None,
        v_upper: npt.ArrayLike | None = None,
    ) -> None:
        lower = np.array(robot.v_lower if v_lower is None else v_lower, dtype=float)
        upper = np.array(robot.v_upper if v_upper is None else v_upper, dtype=float)
        if lower.shape != (robot.nv,) or upper.shape != (robot.nv,):
            raise ValueError(f"velocity limits must have shape ({robot.nv},)")
        if np.any(np.isnan(lower)) or np.any(np.isnan(upper)) or np.any(lower > upper):
            raise ValueError(f"velocity limits must satisfy lower <= upper, got {lower}, {upper}")
        limited = np.flatnonzero(np.isfinite(lower) | np.isfinite(upper))
        self._box = _JointSpaceBox(command, limited)
        self.num_rows = self._box.num_rows
        self._lower_u = np.full(command.dim, -UNBOUNDED)
        self._upper_u = np.full(command.dim, UNBOUNDED)
        lower_f, upper_f = _finite_or_unbounded(lower), _finite_or_unbounded(upper)
        self._lower_u[self._box.direct_commands] = lower_f[self._box.direct_joints]
        self._upper_u[self._box.direct_commands] = upper_f[self._box.direct_joints]
        self._lower_mixed = lower_f[self._box.mixed_joints]
        self._upper_mixed = upper_f[self._box.mixed_joints]

    def compute_qp_bounds(self, state: KinematicState, lower: np.ndarray, upper: np.ndarray) -> None:
        np.maximum(lower, self._lower_u, out=lower)
        np.minimum(upper, self._upper_u, out=upper)

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        self._box.write_rows(state.S, self._lower_mixed, self._upper_mixed, G, h)


class JointPositionLimit(Limit):
    r"""Joint position limits as velocity bounds that shrink near a limit.

    With gaps :math:`d^+ = q_{max} - m - q`, :math:`d^- = q - q_{min} - m` (``m`` a margin),
    the joint velocity is bounded by :math:`-\beta(d^-) \le \dot q \le \beta(d^+)` with

    .. math::

        \beta(d) = \alpha\, d / dt \quad \text{(no deceleration limit, or } d < 0\text{)}

        \beta(d) = a\,dt\left(\sqrt{1 + \frac{2\alpha d}{a\,dt^2}} - 1\right)
        \quad \text{(deceleration limit } a,\ d \ge 0\text{)}

    The first form (mink's ``ConfigurationLimit`` divided by ``dt``) never crosses the
    limit in one step for :math:`\alpha \le 1`. It is not enough when the command's
    acceleration is also limited (:class:`AccelerationLimit`): a joint arriving fast cannot
    brake in time and the QP becomes infeasible. The second form is the largest ``v`` with
    :math:`v\,dt + v^2/(2a) \le \alpha d` (the step plus the stopping distance fit in the
    scaled gap), and it is *viable*: if :math:`u_k \le \beta(d_k)` and
    :math:`d_{k+1} = d_k - u_k dt`, then :math:`u_k - a\,dt \le \beta(d_{k+1})` (because
    :math:`(u-a\,dt)dt + (u-a\,dt)^2/(2a) = u^2/(2a) - a\,dt^2/2 \le \alpha(d_k - u\,dt)`),
    so decelerating at the limit is always allowed and the joint never passes its limit.
    Both forms tend to :math:`\alpha d/dt` as :math:`a \to \infty`. A negative gap (``q``
    already past the limit, e.g. from tracking error) asks for a return at rate
    :math:`\alpha |d| / dt`, capped at ``return_velocity`` (per joint; pass the velocity
    limits so that a joint far past its limit returns at full speed instead of making the QP
    infeasible).

    Joints with infinite limits, and joints the command never moves, add nothing.
    """

    def __init__(
        self,
        robot: RobotModel,
        command: CommandSpace,
        gain: float = 0.95,
        margin: float = 0.0,
        max_deceleration: npt.ArrayLike | None = None,
        return_velocity: npt.ArrayLike | None = None,
    ) -> None:
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        if margin < 0.0:
            raise ValueError(f"margin must be >= 0, got {margin}")
        self.gain = float(gain)
        limited = np.flatnonzero(np.isfinite(robot.q_lower) & np.isfinite(robot.q_upper))
        if np.any(robot.q_upper[limited] - robot.q_lower[limited] < 2.0 * margin):
            raise ValueError(f"margin {margin} leaves an empty joint range")
        self._box = _JointSpaceBox(command, limited)
        self.num_rows = self._box.num_rows
        # The joints this limit handles, direct ones first, then mixed ones; their constants are
        # Python floats: there are few of them, and scalar math beats numpy's per-call overhead.
        joints = np.concatenate([self._box.direct_joints, self._box.mixed_joints])
        self._joints = _as_index(joints)
        self._n_direct = len(self._box.direct_joints)
        self._direct_commands = _as_index(self._box.direct_commands)
        self._upper_list = (robot.q_upper[joints] - margin).tolist()
        self._lower_list = (robot.q_lower[joints] + margin).tolist()
        if max_deceleration is None:
            self._decel_list = [math.inf] * len(joints)
        else:
            decel = np.asarray(max_deceleration, dtype=float)
            if decel.shape != (robot.nv,) or np.any(~(decel > 0.0)):
                raise ValueError(f"max_deceleration must be ({robot.nv},) and > 0, got {max_deceleration!r}")
            self._decel_list = decel[joints].tolist()
        if return_velocity is None:
            self._return_list = [math.inf] * len(joints)
        else:
            cap = np.asarray(return_velocity, dtype=float)
            if cap.shape != (robot.nv,) or np.any(~(cap > 0.0)):
                raise ValueError(f"return_velocity must be ({robot.nv},) and > 0, got {return_velocity!r}")
            self._return_list = cap[joints].tolist()
        self._bound_lower_u = np.full(command.dim, -UNBOUNDED)
        self._bound_upper_u = np.full(command.dim, UNBOUNDED)
        self._dt = math.nan
        self._gain_dt = math.nan
        self._a_dt: list[float] = []
        self._scale: list[float] = []

    def _set_dt(self, dt: float) -> None:
        r"""Cache the dt-dependent factors :math:`\alpha/dt`, :math:`a\,dt` and :math:`2\alpha / (a\,dt^2)`."""
        self._gain_dt = self.gain / dt
        self._a_dt = [a * dt for a in self._decel_list]
        self._scale = [2.0 * self.gain / (a * dt * dt) for a in self._decel_list]
        self._dt = dt

    def velocity_bounds(self, state: KinematicState) -> tuple[list[float], list[float]]:
        """Joint velocity bounds ``(lower, upper)`` of the handled joints (direct ones first):
        ``upper = beta(d+)``, ``lower = -beta(d-)``."""
        if state.dt != self._dt:
            self._set_dt(state.dt)
        q = state.q[self._joints].tolist()
        k_dt = self._gain_dt
        bounds = [
            braking_velocity_bounds(qi, lo, hi, k_dt, a_dt, scale, cap)
            for qi, lo, hi, a_dt, scale, cap in zip(
                q, self._lower_list, self._upper_list, self._a_dt, self._scale, self._return_list
            )
        ]
        return [b[0] for b in bounds], [b[1] for b in bounds]

    def compute_qp_bounds(self, state: KinematicState, lower: np.ndarray, upper: np.ndarray) -> None:
        if self._n_direct == 0:
            return
        v_lower, v_upper = self.velocity_bounds(state)
        nd = self._n_direct
        self._bound_lower_u[self._direct_commands] = v_lower[:nd]
        self._bound_upper_u[self._direct_commands] = v_upper[:nd]
        np.maximum(lower, self._bound_lower_u, out=lower)
        np.minimum(upper, self._bound_upper_u, out=upper)

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        if self.num_rows == 0:
            return
        v_lower, v_upper = self.velocity_bounds(state)
        nd = self._n_direct
        self._box.write_rows(state.S, np.array(v_lower[nd:]), np.array(v_upper[nd:]), G, h)


class AccelerationLimit(Limit):
    r"""Command rate limit relative to the previous command :math:`u_{prev}`:

    .. math::  |u - u_{prev}| \le a_{max}\, dt \quad \text{(componentwise)}

    Inactive when the state has no previous command (``u_prev is None``).

    With ``yielding=True`` the limit gives way to the bounds set before it (position and
    velocity limits: :class:`~.qp.DifferentialIK` applies yielding limits last): where the
    interval :math:`[u_{prev} - a\,dt,\ u_{prev} + a\,dt]` misses the current
    ``[lower, upper]``, that component is pinned to the point of ``[lower, upper]`` nearest
    to it (the smallest acceleration the other limits allow), instead of making the QP
    infeasible. ``yielded`` tells whether that happened at the last call.
    """

    def __init__(self, command: CommandSpace, max_acceleration: npt.ArrayLike, yielding: bool = False) -> None:
        accel = np.asarray(max_acceleration, dtype=float)
        if accel.shape != (command.dim,) or np.any(~(accel > 0.0)):
            raise ValueError(f"max_acceleration must be ({command.dim},) and > 0, got {max_acceleration!r}")
        self.max_acceleration = accel
        self.yielding = bool(yielding)
        self.yielded = False
        self._dt = math.nan
        self._step = np.empty(command.dim)
        self._low = np.empty(command.dim)
        self._high = np.empty(command.dim)

    def compute_qp_bounds(self, state: KinematicState, lower: np.ndarray, upper: np.ndarray) -> None:
        self.yielded = False
        if state.u_prev is None:
            return
        if state.dt != self._dt:
            np.multiply(self.max_acceleration, state.dt, out=self._step)
            self._dt = state.dt
        low, high = self._low, self._high
        np.subtract(state.u_prev, self._step, out=low)
        np.add(state.u_prev, self._step, out=high)
        if self.yielding:
            # A component whose acceleration interval misses [lower, upper] collapses to the
            # nearest point of [lower, upper]: clamp the interval's ends into it.
            self.yielded = float(np.maximum.reduce(np.maximum(lower - high, low - upper))) > 0.0
            if self.yielded:
                np.minimum(low, upper, out=low)
                np.maximum(high, lower, out=high)
        np.maximum(lower, low, out=lower)
        np.minimum(upper, high, out=upper)


class FrameHalfSpaceLimit(Limit):
    r"""Keep a frame's origin in the half-space :math:`n^T p \ge o` (e.g. the end-effector
    above the table top plus a margin: ``n = (0, 0, 1)``, ``o = table_top + margin``).

    Linearised over one step, with gain :math:`\alpha \in (0, 1]`:

    .. math::

        n^T (p + J_p S u\, dt) \ge o + (1 - \alpha)(n^T p - o)
        \iff -dt\, n^T J_p S\, u \le \alpha (n^T p - o)

    (:math:`\alpha = 1`: the predicted position stays in the half-space). One row. The
    offset ``o`` is an attribute so it can change per call (per environment). If the frame is
    already outside, the row asks for a return, which may be infeasible under velocity and
    acceleration limits.
    """

    num_rows = 1

    def __init__(
        self,
        robot: RobotModel,
        frame: str,
        normal: npt.ArrayLike = (0.0, 0.0, 1.0),
        offset: float = 0.0,
        gain: float = 1.0,
    ) -> None:
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
            raise ValueError(f"normal must be a finite non-zero (3,) vector, got {normal!r}")
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        self.frame_id = robot.frame_id(frame)
        self.normal = n / np.linalg.norm(n)
        self.offset = float(offset)
        self.gain = float(gain)

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        J_p = state.frame_jacobian(self.frame_id, LOCAL_WORLD_ALIGNED)[:3]
        p = state.frame_placement(self.frame_id).translation
        np.matmul(self.normal, J_p, out=G[0])
        G[0] *= -state.dt
        h[0] = self.gain * (float(self.normal @ p) - self.offset)


class KeepOutLimit(Limit):
    r"""Keep a frame's origin at least a distance :math:`d_{min}` from a point :math:`c`
    (e.g. this robot's base from the partner's base), linearised over one step.

    With :math:`P` the identity or, for ``planar=True``, the projection onto the world
    ``xy`` plane, :math:`\delta = P(p - c)`, :math:`d = \|\delta\|`, :math:`n = \delta / d`:

    .. math::

        d + dt\, n^T P J_p S u \ge d_{min} + (1 - \alpha)(d - d_{min})
        \iff -dt\, n^T P J_p S\, u \le \alpha (d - d_{min})

    The point's own motion is not modelled. One row; inactive (zero row) while ``point`` is
    ``None`` or when the frame is exactly at the point (the direction is undefined there).
    """

    num_rows = 1

    def __init__(
        self,
        robot: RobotModel,
        frame: str,
        distance: float,
        planar: bool = True,
        gain: float = 1.0,
        point: npt.ArrayLike | None = None,
    ) -> None:
        if not distance > 0.0:
            raise ValueError(f"distance must be > 0, got {distance}")
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        self.frame_id = robot.frame_id(frame)
        self.distance = float(distance)
        self.gain = float(gain)
        self._axes = np.array([1.0, 1.0, 0.0]) if planar else np.ones(3)
        self.point: np.ndarray | None = None
        if point is not None:
            self.set_point(point)

    def set_point(self, point: npt.ArrayLike | None) -> None:
        """Set the point to keep away from (world, ``(3,)``), or ``None`` to deactivate."""
        if point is None:
            self.point = None
            return
        c = np.asarray(point, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"point must be a finite (3,) vector, got {point!r}")
        self.point = c.copy()

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        if self.point is not None:
            delta = self._axes * (state.frame_placement(self.frame_id).translation - self.point)
            d = float(np.sqrt(delta @ delta))
            if d > 0.0:
                J_p = state.frame_jacobian(self.frame_id, LOCAL_WORLD_ALIGNED)[:3]
                np.matmul(delta, J_p, out=G[0])
                G[0] *= -state.dt / d
                h[0] = self.gain * (d - self.distance)
                return
        G[0] = 0.0
        h[0] = UNBOUNDED
