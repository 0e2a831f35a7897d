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

import math
from collections.abc import Sequence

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


def braking_speed(gap, gain_over_dt: float, a_dt, scale, return_speed=math.inf):
    r"""The largest speed towards a boundary at distance ``gap`` that can still stop in time
    (vectorised over numpy arrays; scalars work too):

    .. math::

        \beta(d) = a\,dt\left(\sqrt{1 + \frac{2\alpha d}{a\,dt^2}} - 1\right) \ (d \ge 0),
        \qquad \beta(d) = \max(\alpha d / dt,\ -c) \ (d < 0)

    (:class:`JointPositionLimit` gives the viability argument). ``a_dt = inf`` (no deceleration
    limit) gives :math:`\alpha d / dt` for every ``d``; a negative :math:`\beta` asks for a
    return at that speed, capped at ``return_speed`` :math:`c`.

    Args:
        gap: distance to the boundary (``< 0``: already past it).
        gain_over_dt: :math:`\alpha / dt`.
        a_dt: :math:`a\,dt`, the speed that can be shed in one step.
        scale: :math:`2\alpha / (a\,dt^2)`.
        return_speed: cap :math:`c` on the return speed demanded past the boundary.
    """
    gap = np.asarray(gap, dtype=float)
    a_dt = np.asarray(a_dt, dtype=float)
    limited = np.isfinite(a_dt)
    finite_a_dt = np.where(limited, a_dt, 0.0)
    inside = np.where(limited, finite_a_dt * (np.sqrt(1.0 + scale * np.maximum(gap, 0.0)) - 1.0), gain_over_dt * gap)
    past = np.maximum(gain_over_dt * gap, -np.asarray(return_speed, dtype=float))
    return np.where(gap >= 0.0, inside, past)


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
    :class:`JointPositionLimit` for one joint (:func:`braking_speed` of both gaps)."""
    upper, lower = braking_speed(np.array([q_max - q, q - q_min]), gain_over_dt, a_dt, scale, return_velocity).tolist()
    return -lower, upper


class Limit:
    """A constraint on ``u``: command bounds, ``num_rows`` general rows, or both.

    A base class, not an abstract one: both hooks default to doing nothing, and a subclass
    overrides the one(s) it needs (a bounds-only limit leaves ``compute_qp_inequalities`` alone,
    a rows-only limit ``compute_qp_bounds``).
    """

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

    def write_rows(
        self, S: np.ndarray, lower_mixed: np.ndarray, upper_mixed: np.ndarray, G: np.ndarray, h: np.ndarray
    ) -> None:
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
        q = state.q_limits[self._joints].tolist()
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


def point_jacobian(state: KinematicState, frame_id: int, point: np.ndarray) -> np.ndarray:
    r"""Command-space linear Jacobian ``(3, dim)`` of a point fixed to a frame (world position
    ``point``): :math:`J_v + \omega \times (p - p_f)`, i.e. :math:`J_v - [p - p_f]_\times J_\omega`."""
    J = state.frame_jacobian(frame_id, LOCAL_WORLD_ALIGNED)
    r = point - state.frame_placement(frame_id).translation
    skew = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    return J[:3] - skew @ J[3:]


class HalfSpaceLimit(Limit):
    r"""Keep points fixed to the robot (e.g. the corners of the finger pads and the palm) in the
    half-space :math:`n^T p \ge o` (above the table top plus a clearance), braking-aware.

    For point ``i`` with clearance :math:`d_i = n^T p_i - o` and normal speed
    :math:`w_i = c_i^T u`, :math:`c_i = n^T J_{p,i} S` (command-space point Jacobian), one row
    per point:

    .. math::

        -c_i^T u \le \beta_i(d_i), \qquad
        a_{n,i} = \rho \sum_k |c_{ik}|\, a_k\, f_k, \qquad
        f_k = \min\big(1, g_k / \delta_k\big)

    with :math:`\beta_i` the braking speed of :func:`braking_speed` for the normal
    deceleration :math:`a_{n,i}`: the point may approach the plane only as fast as it can still
    stop before it within the scaled gap :math:`\alpha d_i`. :math:`\sum_k |c_{ik}| a_k` is the
    most the acceleration limits (:math:`a_k` per command component, ``max_acceleration``) let
    the point's normal speed change per second; a joint counts only as far as it can move the
    way that lifts the point: :math:`g_k` is its distance to its position limit in that
    direction (``sign(c_ik)``), :math:`\delta_k = \dot q_{max,k}^2 / (2 a_k)` its stopping
    distance from full speed (:math:`f_k = 1` for commands without a position limit, e.g. the
    base). :math:`\rho` (``share``, default 0.1) of that capacity is assumed for braking.

    Viability (why the next QP stays feasible): take a command ``u`` that meets every row and
    the state it produces, :math:`d_i' \approx d_i + w_i dt`. The braking argument of
    :class:`JointPositionLimit` applies to :math:`w_i`: if :math:`-w_i \le \beta_i(d_i)` then
    :math:`-(w_i + a_{n,i} dt) \le \beta_i(d_i')`, so raising the normal speed by
    :math:`a_{n,i}\,dt` restores the row; the acceleration window allows
    :math:`\sum_k |c_{ik}| a_k\,dt`, :math:`1/\rho` times that. The rest is the reserve for what
    the argument neglects: the change of :math:`c_i` over a step (the arm's rotation), joints
    that their own limits force to brake while they were lifting the point, and several points
    asking for different directions (the lift, :math:`c_{i,lift} = 1` for every point, raises
    them all). The reserve is not a proof for arbitrary motion: a joint lifting the point while
    it runs into its own limit is forced to brake by up to :math:`|c_{ik}| a_k dt` per step, which
    no scalar form can cover in every state. Measured on random references driving the hand into
    the table and the joints into their limits (64 robots x 600 steps): :math:`\rho = 0.5` left
    0.17 % of the QPs infeasible and let a pad 16 mm into the clearance, :math:`\rho = 0.25`
    0.08 % and 1.9 mm, :math:`\rho = 0.1` 0.04 % and 0.5 mm; the fallback ladder covers the rest.
    With ``max_acceleration=None`` the row is the plain :math:`\alpha d_i / dt` (mink's form
    over ``dt``), which is not viable under an acceleration limit. The offset is an attribute so
    it can change per call (per environment).
    """

    def __init__(
        self,
        robot: RobotModel,
        points: Sequence[tuple[str, npt.ArrayLike]],
        normal: npt.ArrayLike = (0.0, 0.0, 1.0),
        offset: float = 0.0,
        gain: float = 1.0,
        max_acceleration: npt.ArrayLike | None = None,
        share: float = 0.1,
        command: CommandSpace | None = None,
    ) -> None:
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0.0:
            raise ValueError(f"normal must be a finite non-zero (3,) vector, got {normal!r}")
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        if not 0.0 < share <= 1.0:
            raise ValueError(f"share must be in (0, 1], got {share}")
        if max_acceleration is not None and np.any(~(np.asarray(max_acceleration, dtype=float) > 0.0)):
            raise ValueError(f"max_acceleration must be > 0, got {max_acceleration!r}")
        if len(points) == 0:
            raise ValueError("HalfSpaceLimit needs at least one point")
        self.points = [
            (robot.frame_id(frame), np.asarray(offset_, dtype=float).reshape(3)) for frame, offset_ in points
        ]
        self.num_rows = len(self.points)
        self.normal = n / np.linalg.norm(n)
        self.offset = float(offset)
        self.gain = float(gain)
        self.share = float(share)
        self.max_acceleration = None if max_acceleration is None else np.asarray(max_acceleration, dtype=float)
        if self.max_acceleration is not None:
            if command is None or self.max_acceleration.shape != (command.dim,):
                raise ValueError(
                    "a braking-aware HalfSpaceLimit needs the command space and one max_acceleration per command"
                )
            # Per command: its direct joint's position limits and full-speed stopping distance.
            self.limited_joint = np.full(command.dim, -1, dtype=np.intp)
            self.q_lower = np.full(command.dim, -np.inf)
            self.q_upper = np.full(command.dim, np.inf)
            self.stopping = np.ones(command.dim)
            for j, k in enumerate(command.command_of_joint):
                if k >= 0 and np.isfinite(robot.q_lower[j]) and np.isfinite(robot.q_upper[j]):
                    v = min(robot.v_upper[j], -robot.v_lower[j])
                    self.limited_joint[k] = j
                    self.q_lower[k], self.q_upper[k] = robot.q_lower[j], robot.q_upper[j]
                    self.stopping[k] = v * v / (2.0 * self.max_acceleration[k]) if np.isfinite(v) else np.inf
            self._limited_commands = np.flatnonzero(self.limited_joint >= 0)

    def rows(self, rates: np.ndarray, clearance: np.ndarray, q: np.ndarray, dt: float) -> np.ndarray:
        """The rows' right-hand sides :math:`\beta_i(d_i)` for normal-rate rows ``rates`` ``(..., P, dim)``
        (:math:`c_i`), clearances ``(..., P)`` and configurations ``q`` ``(..., nq)`` (shared by the
        batched safety filter)."""
        if self.max_acceleration is None:
            return self.gain / dt * clearance
        capacity = np.abs(rates) * self.max_acceleration  # (..., P, dim)
        k = self._limited_commands
        q_cmd = q[..., self.limited_joint[k]][..., None, :]  # (..., 1, L)
        room = np.where(rates[..., k] > 0.0, self.q_upper[k] - q_cmd, q_cmd - self.q_lower[k])
        capacity[..., k] *= np.clip(room / self.stopping[k], 0.0, 1.0)
        a_dt = np.maximum(self.share * dt * capacity.sum(axis=-1), 1e-12)
        return braking_speed(clearance, self.gain / dt, a_dt, 2.0 * self.gain / (a_dt * dt))

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        clearance = np.empty(self.num_rows)
        for i, (frame_id, offset) in enumerate(self.points):
            p = state.frame_placement(frame_id).act(offset)
            np.matmul(-self.normal, point_jacobian(state, frame_id, p), out=G[i])
            clearance[i] = float(self.normal @ p) - self.offset
        h[:] = self.rows(-G, clearance, state.q, state.dt)


class KeepOutLimit(Limit):
    r"""Keep a frame's origin (this robot's base) at least :math:`d_{min}` from a point
    :math:`c` (the partner's base), braking-aware and sharing the gap.

    ``point`` is in the robot's own origin frame, the frame its configuration ``q`` (and every
    Pinocchio placement) lives in; a caller with a world point transforms it first (robot 1 of
    the environment is turned by pi). With :math:`P` the identity or, for ``planar=True``, the
    projection on the ``xy`` plane, :math:`\delta = P(p - c)`, :math:`d = \|\delta\|`,
    :math:`\hat n = \delta / d`:

    .. math::  -\hat n^T P J_p S\, u \le \beta\big(\sigma (d - d_{min})\big)

    with :math:`\beta` of :func:`braking_speed` for the deceleration ``deceleration`` and
    :math:`\sigma` = ``share`` (default 1/2): both robots run the same filter against each
    other, so each may close only its share of the gap and each brakes within it; together they
    stop before :math:`d_{min}`. Viable like :class:`HalfSpaceLimit`: the base can change its
    velocity by its acceleration limit in any planar direction, so ``deceleration`` at most the
    base's acceleration limit keeps the next row satisfiable (the planar distance is convex, so
    the linearisation is conservative). One row; inactive (zero row) while ``point`` is
    ``None`` or when the frame is exactly at the point.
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
        deceleration: float | None = None,
        share: float = 0.5,
    ) -> None:
        if not distance > 0.0:
            raise ValueError(f"distance must be > 0, got {distance}")
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain}")
        if not 0.0 < share <= 1.0:
            raise ValueError(f"share must be in (0, 1], got {share}")
        if deceleration is not None and not deceleration > 0.0:
            raise ValueError(f"deceleration must be > 0, got {deceleration}")
        self.frame_id = robot.frame_id(frame)
        self.distance = float(distance)
        self.gain = float(gain)
        self.share = float(share)
        self.deceleration = math.inf if deceleration is None else float(deceleration)
        self.axes = np.array([1.0, 1.0, 0.0]) if planar else np.ones(3)
        self.point: np.ndarray | None = None
        if point is not None:
            self.set_point(point)

    def set_point(self, point: npt.ArrayLike | None) -> None:
        """Set the point to keep away from (robot origin frame, ``(3,)``), or ``None`` to deactivate."""
        if point is None:
            self.point = None
            return
        c = np.asarray(point, dtype=float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"point must be a finite (3,) vector, got {point!r}")
        self.point = c.copy()

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        if self.point is not None:
            delta = self.axes * (state.frame_placement(self.frame_id).translation - self.point)
            d = float(np.sqrt(delta @ delta))
            if d > 0.0:
                dt = state.dt
                a_dt = self.deceleration * dt
                scale = 2.0 * self.gain / (a_dt * dt) if math.isfinite(a_dt) else 0.0
                J_p = state.frame_jacobian(self.frame_id, LOCAL_WORLD_ALIGNED)[:3]
                np.matmul(delta, J_p, out=G[0])
                G[0] *= -1.0 / d
                h[0] = float(braking_speed(self.share * (d - self.distance), self.gain / dt, a_dt, scale))
                return
        G[0] = 0.0
        h[0] = UNBOUNDED


class CommandBoundsLimit(Limit):
    """Constant bounds on command components (e.g. the base's per-axis speed in its own frame)."""

    def __init__(self, command: CommandSpace, lower: npt.ArrayLike, upper: npt.ArrayLike) -> None:
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        if (
            self.lower.shape != (command.dim,)
            or self.upper.shape != (command.dim,)
            or np.any(~(self.lower <= self.upper))
        ):
            raise ValueError(
                f"command bounds must be ({command.dim},) each with lower <= upper, got {lower!r}, {upper!r}"
            )

    def compute_qp_bounds(self, state: KinematicState, lower: np.ndarray, upper: np.ndarray) -> None:
        np.maximum(lower, self.lower, out=lower)
        np.minimum(upper, self.upper, out=upper)


class PlanarSpeedLimit(Limit):
    r"""The base's planar speed :math:`\|(v_x, v_y)\| \le v_{max}` (base frame), as the ``sides``
    rows of a regular polygon inscribed in that circle with a vertex on ``direction``:

    .. math::  \cos\phi_k v_x + \sin\phi_k v_y \le v_{max} \cos(\pi / K),
        \qquad \phi_k = \theta + \pi / K + 2\pi k / K

    (:math:`\theta` = ``direction``, :math:`K` = ``sides``). The polygon lies inside the circle,
    so every command it admits respects the speed limit; the safety filter puts the vertex on the
    reference's own direction, so a reference within the circle (scaled into it, direction kept,
    as nav2's velocity smoother does) passes unchanged. Rotation-invariant: no yaw dependence.
    Viable: every polygon contains the disc of radius :math:`v_{max}\cos(\pi/K)`, so from any
    command inside the circle the acceleration box (half-width :math:`a\,dt` per axis) reaches
    the next polygon whenever :math:`a\,dt \ge v_{max}(1 - \cos(\pi/K))` (checked by the filter).
    Commands ``0`` and ``1`` of the command space are the base's planar velocity.
    """

    def __init__(self, command: CommandSpace, max_speed: float, sides: int = 12) -> None:
        if not max_speed > 0.0:
            raise ValueError(f"max_speed must be > 0, got {max_speed}")
        if sides < 3:
            raise ValueError(f"sides must be >= 3, got {sides}")
        self.max_speed = float(max_speed)
        self.sides = int(sides)
        self.num_rows = self.sides
        self.direction = 0.0
        self.inradius = self.max_speed * math.cos(math.pi / self.sides)

    def normals(self, direction: npt.ArrayLike) -> np.ndarray:
        """Face normals ``(..., K, 2)`` of the polygons with a vertex on each ``direction``."""
        phi = np.asarray(direction, dtype=float)[..., None] + math.pi / self.sides * (1.0 + 2.0 * np.arange(self.sides))
        return np.stack([np.cos(phi), np.sin(phi)], axis=-1)

    def compute_qp_inequalities(self, state: KinematicState, G: np.ndarray, h: np.ndarray) -> None:
        G[:] = 0.0
        G[:, :2] = self.normals(self.direction)
        h[:] = self.inradius
