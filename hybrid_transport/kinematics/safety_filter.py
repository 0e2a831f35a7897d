r"""The safety filter: a whole-body QP between any controller's velocity references and the actuators.

Per robot, the reference and the output are the 5-D command of
:class:`~.command_space.BaseFrameCommand`, ``u = [base v_x, base v_y (base frame),
arm_lift rate, arm_flex rate, wrist_flex rate]``; base yaw rate is held at zero and the
fingers are outside the QP (the gripper torque bypasses it). The filter solves

.. math::

    \min_u\ \tfrac12 \|J_u (u - u_{ref})\|^2_{W_\nu} + \tfrac12 \|u - u_{ref}\|^2_{W_u}
    \quad\text{s.t.}\quad
    \begin{cases}
      -\beta(q - q_{min}) \le \dot q_{arm} \le \beta(q_{max} - q) & \text{position, braking-aware} \\
      \dot q_{min} \le S(q) u \le \dot q_{max} & \text{actuator velocity ranges} \\
      |u - u_{prev}| \le a_{max}\, dt & \text{acceleration} \\
      n^T (p_{ee} + J_p u\, dt) \ge o & \text{optional half-space} \\
      \|P(p_f + J_p u\, dt - c)\| \ge d_{min} & \text{optional keep-out (linearised)}
    \end{cases}

(:class:`~.tasks.ReferenceTrackingTask` and :mod:`.limits`). With no limit active the
output is the reference itself (checked first, without a solve); when one joint saturates,
the others (base included) take over its share of the end-effector twist.

Bad input:

* :meth:`SafetyFilter.filter` (one robot) raises ``ValueError`` for a wrong-shaped or
  non-finite ``q``, ``u_ref`` or ``u_prev``.
* :meth:`SafetyFilter.filter_batch` (many robots) raises ``ValueError`` only for wrong
  *shapes* of the whole batch; it never raises for one row. A row with a non-finite
  reference, previous command or configuration, and a row whose QP is infeasible or whose
  solver fails, gets the safe stop ``u = 0`` and a status saying why
  (:class:`FilterStatus`), so one bad environment does not poison the batch. The caller
  counts statuses; the filter also keeps running totals (:class:`FilterCounters`).

A safe stop is a velocity jump to zero: it respects position and velocity limits but not
the acceleration limit. The position limit brakes within the acceleration limit
(:class:`~.limits.JointPositionLimit`), so as long as ``q`` follows the commands the
constraints stay feasible; when ``q`` does not (tracking error), the acceleration limit
gives way by default (status ``ACCELERATION_RELAXED``) rather than forcing a safe stop, and
a joint found past its limit returns at most at its velocity limit.

With ``enabled=False`` the reference is only clipped to the actuator velocity ranges (in
joint space, so each base actuator's world-frame velocity is within its ``ctrlrange``).
"""

from __future__ import annotations

import enum
import math
import operator
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hybrid_transport.kinematics.command_space import BaseFrameCommand
from hybrid_transport.kinematics.limits import (
    UNBOUNDED,
    AccelerationLimit,
    FrameHalfSpaceLimit,
    JointPositionLimit,
    JointVelocityLimit,
    KeepOutLimit,
    Limit,
    braking_velocity_bounds,
)
from hybrid_transport.kinematics.qp import (
    DAQP_INFEASIBLE,
    DEFAULT_SOLVER,
    DaqpDirect,
    DifferentialIK,
    QuadraticProgram,
    make_solver,
    solve_or_none,
)
from hybrid_transport.kinematics.robot_model import (
    ARM_JOINTS,
    BASE_FRAME,
    BASE_JOINTS,
    EE_FRAME,
    LOCAL_WORLD_ALIGNED,
    RobotModel,
)
from hybrid_transport.kinematics.state import KinematicState
from hybrid_transport.kinematics.tasks import ReferenceTrackingTask

COMMAND_DIM = 5
_COMMAND_SHAPE = (COMMAND_DIM,)
_BASE_ROWS = 4  # +-(world x, world y) base velocity rows

#: Slack on the feasibility test of the reference (constraint units: m/s, rad/s).
_FEASIBILITY_TOL = 1e-12


class FilterStatus(enum.IntEnum):
    """Per-call (per-row) outcome. Statuses from ``INFEASIBLE`` on come with the safe stop ``u = 0``."""

    OK = 0  # u is the filter's answer (the reference itself when it was already safe)
    ACCELERATION_RELAXED = 1  # u is the answer, but the acceleration limit had to give way to a position/velocity limit
    INFEASIBLE = 2  # the limits admit no command (e.g. a half-space the end-effector cannot return to in one step)
    SOLVER_FAILED = 3  # the QP solver returned no solution
    INVALID_REFERENCE = 4  # batch only: non-finite u_ref or u_prev in this row
    INVALID_STATE = 5  # batch only: non-finite q in this row


# Module-level aliases: the per-call code compares statuses without enum attribute lookups.
_OK = FilterStatus.OK
_ACCELERATION_RELAXED = FilterStatus.ACCELERATION_RELAXED
_INFEASIBLE = FilterStatus.INFEASIBLE
_SOLVER_FAILED = FilterStatus.SOLVER_FAILED


@dataclass(frozen=True)
class HalfSpaceConfig:
    """Keep ``frame`` in ``normal . p >= offset`` (see :class:`~.limits.FrameHalfSpaceLimit`)."""

    frame: str = EE_FRAME
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    offset: float = 0.0
    gain: float = 1.0


@dataclass(frozen=True)
class KeepOutConfig:
    """Keep ``frame`` at least ``distance`` from a per-call point (see :class:`~.limits.KeepOutLimit`)."""

    frame: str = BASE_FRAME
    distance: float = 0.6
    planar: bool = True
    gain: float = 1.0


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Weights and limits of the safety filter.

    Attributes:
        frame: the frame whose twist the filter keeps (the end-effector).
        twist_weight: weights of the squared twist error ``[v (m/s); w (rad/s)]``; the default
            weighs 1 rad/s like 0.2 m/s.
        joint_weight: weight(s) of the squared command error (``> 0``: keeps the QP strictly convex).
        max_acceleration: per command component (m/s^2 for the base and lift, rad/s^2 for flex, wrist).
        acceleration_yields: where the acceleration limit and a position/velocity limit cannot
            both hold (``q`` inconsistent with the previous command, e.g. after a tracking
            error), brake with the least acceleration the others allow (status
            ``ACCELERATION_RELAXED``) instead of declaring the QP infeasible (safe stop).
        position_gain: :math:`\\alpha` of :class:`~.limits.JointPositionLimit`.
        position_margin: distance kept from each joint limit (m or rad).
        solver: QP solver name (:data:`~.qp.SOLVERS`).
        intervention_tol: an output farther than this (max-norm) from the reference is an intervention.
        half_space: optional end-effector half-space.
        keep_out: optional keep-out distance from a point given per call.
    """

    frame: str = EE_FRAME
    twist_weight: tuple[float, ...] = (1.0, 1.0, 1.0, 0.04, 0.04, 0.04)
    joint_weight: float | tuple[float, ...] = 0.01
    max_acceleration: tuple[float, ...] = (0.5, 0.5, 0.4, 2.5, 3.0)
    acceleration_yields: bool = True
    position_gain: float = 0.95
    position_margin: float = 0.0
    solver: str = DEFAULT_SOLVER
    intervention_tol: float = 1e-6
    half_space: HalfSpaceConfig | None = None
    keep_out: KeepOutConfig | None = None

    def __post_init__(self) -> None:
        if np.any(np.asarray(self.joint_weight, dtype=float) <= 0.0):
            raise ValueError(f"joint_weight must be > 0, got {self.joint_weight!r}")
        if len(self.max_acceleration) != COMMAND_DIM:
            raise ValueError(f"max_acceleration needs {COMMAND_DIM} entries, got {self.max_acceleration!r}")
        if not self.intervention_tol >= 0.0:
            raise ValueError(f"intervention_tol must be >= 0, got {self.intervention_tol}")


@dataclass(slots=True)
class FilterResult:
    """One robot's filtered command."""

    u: np.ndarray
    status: FilterStatus
    intervened: bool


@dataclass
class BatchFilterResult:
    """A batch of filtered commands: ``u`` ``(M, 5)``, ``status`` ``(M,)`` (:class:`FilterStatus` values), ``intervened`` ``(M,)``."""

    u: np.ndarray
    status: np.ndarray
    intervened: np.ndarray


@dataclass
class FilterCounters:
    """Running totals since construction or :meth:`SafetyFilter.reset_counters` (one per robot-call)."""

    calls: int = 0
    interventions: int = 0
    by_status: dict[FilterStatus, int] = field(default_factory=lambda: {s: 0 for s in FilterStatus})


class SafetyFilter:
    """Filter 5-D velocity references of one robot kind through the whole-body QP.

    Args:
        robot: the robot model (one :class:`RobotModel` can serve every robot of a batch; the
            filter writes into its ``data``, so a model must not be shared across threads).
        enabled: ``False`` passes references through, clipped to the actuator ranges only.
        dt: control period (s): commands are held this long.
        config: weights and limits (:class:`SafetyFilterConfig`).

    The QP is the one :meth:`equivalent_ik` composes from :mod:`.tasks` and :mod:`.limits`;
    the filter evaluates it with a fused kernel, because it runs for every robot at every
    control step: the bounds are computed with scalar arithmetic on the five components, the
    feasibility test of the reference needs no kinematics (a feasible reference is the
    answer), and the base velocity rows change only with the yaw.
    """

    def __init__(
        self,
        robot: RobotModel,
        enabled: bool = True,
        dt: float = 0.05,
        config: SafetyFilterConfig | None = None,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.robot = robot
        self.enabled = bool(enabled)
        self.config = cfg = config if config is not None else SafetyFilterConfig()
        self.dt = float(dt)
        self.command = BaseFrameCommand(robot)
        self.max_acceleration = np.asarray(cfg.max_acceleration, dtype=float)
        if np.any(~(self.max_acceleration > 0.0)):
            raise ValueError(f"max_acceleration must be > 0, got {cfg.max_acceleration!r}")
        self._tol = cfg.intervention_tol

        # Indices: base slides and yaw in q; the arm joints are the direct commands 2..4.
        self._i_x = robot.joint_index(BASE_JOINTS[0])
        self._i_y = robot.joint_index(BASE_JOINTS[1])
        self._i_yaw = robot.joint_index(BASE_JOINTS[2])
        arm = [robot.joint_index(name) for name in ARM_JOINTS]
        if list(self.command.command_of_joint[arm]) != [2, 3, 4]:
            raise ValueError("BaseFrameCommand must map the arm joints to commands 2, 3, 4")

        # Constant per-component data as Python floats (scalar math beats numpy on 5 entries).
        def finite(x: float) -> float:
            return float(np.clip(x, -UNBOUNDED, UNBOUNDED))

        v_lo, v_hi = robot.v_lower, robot.v_upper
        self._v_lower = [-UNBOUNDED, -UNBOUNDED] + [finite(v_lo[j]) for j in arm]
        self._v_upper = [UNBOUNDED, UNBOUNDED] + [finite(v_hi[j]) for j in arm]
        # World-frame base slide ranges: (x_min, x_max, y_min, y_max).
        self._base_v = [finite(v_lo[self._i_x]), finite(v_hi[self._i_x]), finite(v_lo[self._i_y]), finite(v_hi[self._i_y])]
        self._accel_step = (self.max_acceleration * self.dt).tolist()
        margin = cfg.position_margin
        self._q_lower = [float(robot.q_lower[j]) + margin for j in arm]
        self._q_upper = [float(robot.q_upper[j]) - margin for j in arm]
        if not all(lo < hi for lo, hi in zip(self._q_lower, self._q_upper)):
            raise ValueError(f"position_margin {margin} leaves an empty arm joint range")
        if not 0.0 < cfg.position_gain <= 1.0:
            raise ValueError(f"position_gain must be in (0, 1], got {cfg.position_gain}")
        self._gain_dt = cfg.position_gain / self.dt
        # Per arm joint: (command k, joint j, q_min, q_max, a dt, 2 alpha / (a dt^2), return cap),
        # the cap past a limit being the joint's velocity limit.
        self._arm_params = [
            (
                k,
                j,
                lo,
                hi,
                self._accel_step[k],
                2.0 * cfg.position_gain / (self._accel_step[k] * self.dt),
                min(self._v_upper[k], -self._v_lower[k]),
            )
            for k, j, lo, hi in zip(range(2, 5), arm, self._q_lower, self._q_upper)
        ]
        self._yields = cfg.acceleration_yields

        # Cost: H_t = (W^1/2 J_u)^T (W^1/2 J_u) + W_u.
        self._frame_id = robot.frame_id(cfg.frame)
        self._sqrt_twist_weight = np.sqrt(np.asarray(cfg.twist_weight, dtype=float))[:, None]
        self._joint_weight = np.broadcast_to(np.asarray(cfg.joint_weight, dtype=float), (COMMAND_DIM,)).copy()
        if self._sqrt_twist_weight.shape != (6, 1) or np.any(~np.isfinite(self._sqrt_twist_weight)):
            raise ValueError(f"twist_weight must be 6 finite weights >= 0, got {cfg.twist_weight!r}")
        # B = [W_nu^1/2 J_u; W_u^1/2], so that H_t = B^T B in one product.
        self._B = np.zeros((6 + COMMAND_DIM, COMMAND_DIM))
        self._B[6:] = np.diag(np.sqrt(self._joint_weight))
        # Scale only the twist rows whose weight is not 1 (by default the angular block).
        sw = self._sqrt_twist_weight[:, 0]
        rows = np.flatnonzero(sw != 1.0)
        self._weighted_rows = slice(0, 0)
        self._row_scale: float | np.ndarray = 1.0
        if len(rows) and np.all(sw[rows] == sw[rows[0]]) and np.array_equal(rows, np.arange(rows[0], rows[-1] + 1)):
            self._weighted_rows = slice(int(rows[0]), int(rows[-1]) + 1)
            self._row_scale = float(sw[rows[0]])
        elif len(rows):
            self._weighted_rows = slice(0, 6)
            self._row_scale = self._sqrt_twist_weight

        # Optional rows (generic limits writing into rows 4.. of G).
        self.half_space: FrameHalfSpaceLimit | None = None
        if cfg.half_space is not None:
            hs = cfg.half_space
            self.half_space = FrameHalfSpaceLimit(robot, hs.frame, hs.normal, hs.offset, hs.gain)
        self.keep_out: KeepOutLimit | None = None
        if cfg.keep_out is not None:
            ko = cfg.keep_out
            self.keep_out = KeepOutLimit(robot, ko.frame, ko.distance, planar=ko.planar, gain=ko.gain)
        self._row_limits: list[Limit] = [lim for lim in (self.half_space, self.keep_out) if lim is not None]
        n_rows = _BASE_ROWS + sum(lim.num_rows for lim in self._row_limits)
        self.qp = QuadraticProgram(COMMAND_DIM, n_rows)
        self._solver = make_solver(cfg.solver, COMMAND_DIM, n_rows)
        self._state = KinematicState(robot, self.command, self.dt)
        self.qp.h[:_BASE_ROWS] = [self._base_v[1], self._base_v[3], -self._base_v[0], -self._base_v[2]]
        self._G_extra = self.qp.G[_BASE_ROWS:]
        self._h_extra = self.qp.h[_BASE_ROWS:]
        self._S = self.command.selection(np.zeros(robot.nq)).copy()
        self._yaw = math.nan
        self.counters = FilterCounters()

    def equivalent_ik(self, solver: str | None = None) -> DifferentialIK:
        """The filter's QP composed from the generic pieces, over ``u`` (for checks and for
        controllers that want to extend it); its :class:`~.tasks.ReferenceTrackingTask` is
        ``tasks[0]`` (set its reference before solving). Half-space / keep-out limits are
        shared with this filter (same offset and point)."""
        cfg = self.config
        deceleration = np.full(self.robot.nv, np.inf)
        for j, k in enumerate(self.command.command_of_joint):
            if k >= 0:
                deceleration[j] = self.max_acceleration[k]
        tracking = ReferenceTrackingTask(
            self.robot, COMMAND_DIM, cfg.frame, twist_weight=cfg.twist_weight, joint_weight=cfg.joint_weight
        )
        limits: list[Limit] = [
            JointPositionLimit(
                self.robot,
                self.command,
                cfg.position_gain,
                cfg.position_margin,
                max_deceleration=deceleration,
                return_velocity=np.minimum(self.robot.v_upper, -self.robot.v_lower),
            ),
            JointVelocityLimit(self.robot, self.command),
            AccelerationLimit(self.command, self.max_acceleration, yielding=cfg.acceleration_yields),
            *self._row_limits,
        ]
        return DifferentialIK(
            self.robot, self.command, [tracking], limits, self.dt, solver=solver or cfg.solver, damping=0.0
        )

    # ------------------------------------------------------------------------ public API
    def filter(
        self,
        q: npt.ArrayLike,
        u_ref: npt.ArrayLike,
        u_prev: npt.ArrayLike | None = None,
        *,
        half_space_offset: float | None = None,
        keep_out_point: npt.ArrayLike | None = None,
    ) -> FilterResult:
        """Filter one robot's reference.

        Args:
            q: the robot's joint configuration ``(8,)``.
            u_ref: the reference command ``(5,)``.
            u_prev: the previous command sent ``(5,)``; ``None`` (first step) disables the
                acceleration limit for this call.
            half_space_offset: this call's half-space offset (default: the configured one).
            keep_out_point: this call's keep-out point ``(3,)`` (``None``: no keep-out).

        Raises:
            ValueError: wrong shape or non-finite ``q``, ``u_ref`` or ``u_prev``.
        """
        q_arr = np.asarray(q, dtype=float)
        ref = np.asarray(u_ref, dtype=float)
        prev = None if u_prev is None else np.asarray(u_prev, dtype=float)
        if q_arr.shape != (self.robot.nq,) or ref.shape != _COMMAND_SHAPE or (prev is not None and prev.shape != _COMMAND_SHAPE):
            _check_shape(q_arr, self.robot.nq, "q")
            _check_shape(ref, COMMAND_DIM, "u_ref")
            _check_shape(prev, COMMAND_DIM, "u_prev")
        q_list, ref_list = q_arr.tolist(), ref.tolist()
        prev_list = None if prev is None else prev.tolist()
        if not all(map(math.isfinite, q_list + ref_list + (prev_list or []))):
            for name, values in (("q", q_arr), ("u_ref", ref), ("u_prev", prev)):
                if values is not None and not np.all(np.isfinite(values)):
                    raise ValueError(f"{name} must be finite, got {values}")
        if self._row_limits:
            self._set_row_context(half_space_offset, keep_out_point)
        u, status = self._filter_row(q_arr, q_list, ref, ref_list, prev, prev_list)
        intervened = status >= _INFEASIBLE or max(map(abs, map(operator.sub, u.tolist(), ref_list))) > self._tol
        counters = self.counters
        counters.calls += 1
        counters.interventions += intervened
        counters.by_status[status] += 1
        return FilterResult(u, status, intervened)

    def filter_batch(
        self,
        q: npt.ArrayLike,
        u_ref: npt.ArrayLike,
        u_prev: npt.ArrayLike | None = None,
        *,
        half_space_offsets: npt.ArrayLike | None = None,
        keep_out_points: npt.ArrayLike | None = None,
    ) -> BatchFilterResult:
        """Filter ``M`` robots' references; never raises for a single row (see the module docstring).

        Args:
            q: ``(M, 8)`` configurations.
            u_ref: ``(M, 5)`` references.
            u_prev: ``(M, 5)`` previous commands, or ``None`` (no acceleration limit).
            half_space_offsets: ``(M,)`` per-row half-space offsets (default: the configured one).
            keep_out_points: ``(M, 3)`` per-row keep-out points (rows of NaN: no keep-out for that row).

        Raises:
            ValueError: only when an argument's shape does not fit ``M``.
        """
        q_arr = np.asarray(q, dtype=float)
        ref = np.asarray(u_ref, dtype=float)
        if q_arr.ndim != 2 or q_arr.shape[1] != self.robot.nq:
            raise ValueError(f"q must have shape (M, {self.robot.nq}), got {q_arr.shape}")
        M = q_arr.shape[0]
        if ref.shape != (M, COMMAND_DIM):
            raise ValueError(f"u_ref must have shape ({M}, {COMMAND_DIM}), got {ref.shape}")
        prev = None if u_prev is None else np.asarray(u_prev, dtype=float)
        if prev is not None and prev.shape != (M, COMMAND_DIM):
            raise ValueError(f"u_prev must have shape ({M}, {COMMAND_DIM}), got {prev.shape}")
        offsets = None if half_space_offsets is None else np.asarray(half_space_offsets, dtype=float)
        if offsets is not None and offsets.shape != (M,):
            raise ValueError(f"half_space_offsets must have shape ({M},), got {offsets.shape}")
        points = None if keep_out_points is None else np.asarray(keep_out_points, dtype=float)
        if points is not None and points.shape != (M, 3):
            raise ValueError(f"keep_out_points must have shape ({M}, 3), got {points.shape}")

        u = np.zeros((M, COMMAND_DIM))
        status = np.full(M, FilterStatus.OK, dtype=np.int8)
        valid_state = np.all(np.isfinite(q_arr), axis=1)
        valid_ref = np.all(np.isfinite(ref), axis=1)
        if prev is not None:
            valid_ref &= np.all(np.isfinite(prev), axis=1)
        status[~valid_ref] = FilterStatus.INVALID_REFERENCE
        status[~valid_state] = FilterStatus.INVALID_STATE
        has_row_limits = bool(self._row_limits)
        q_lists, ref_lists = q_arr.tolist(), ref.tolist()
        prev_lists = None if prev is None else prev.tolist()
        for i in np.flatnonzero(valid_state & valid_ref).tolist():
            if has_row_limits:
                offset = None if offsets is None or not math.isfinite(offsets[i]) else float(offsets[i])
                point = None if points is None or not np.all(np.isfinite(points[i])) else points[i]
                self._set_row_context(offset, point)
            if prev is None:
                u[i], status[i] = self._filter_row(q_arr[i], q_lists[i], ref[i], ref_lists[i], None, None)
            else:
                u[i], status[i] = self._filter_row(q_arr[i], q_lists[i], ref[i], ref_lists[i], prev[i], prev_lists[i])
        with np.errstate(invalid="ignore"):
            intervened = np.max(np.abs(u - ref), axis=1) > self.config.intervention_tol
        intervened |= status >= FilterStatus.INFEASIBLE
        self.counters.calls += M
        self.counters.interventions += int(np.count_nonzero(intervened))
        for s, n in zip(*np.unique(status, return_counts=True)):
            self.counters.by_status[FilterStatus(int(s))] += int(n)
        return BatchFilterResult(u, status, intervened)

    def reset_counters(self) -> None:
        """Zero the running totals."""
        self.counters = FilterCounters()

    # -------------------------------------------------------------------------- internals
    def _set_row_context(self, half_space_offset: float | None, keep_out_point: npt.ArrayLike | None) -> None:
        if self.half_space is not None:
            default = self.config.half_space.offset if self.config.half_space is not None else 0.0
            self.half_space.offset = default if half_space_offset is None else float(half_space_offset)
        if self.keep_out is not None:
            self.keep_out.set_point(keep_out_point)

    def _command_bounds(self, q: list[float], u_prev: list[float] | None) -> tuple[list[float], list[float], bool]:
        """Command bounds ``(lower, upper, acceleration_yielded)``: velocity, position (arm), acceleration."""
        lower = self._v_lower[:]
        upper = self._v_upper[:]
        k_dt = self._gain_dt
        for k, j, q_min, q_max, a_dt, scale, cap in self._arm_params:
            lo, hi = braking_velocity_bounds(q[j], q_min, q_max, k_dt, a_dt, scale, cap)
            if lo > lower[k]:
                lower[k] = lo
            if hi < upper[k]:
                upper[k] = hi
        if u_prev is None:
            return lower, upper, False
        yielded = False
        for k, (p, step) in enumerate(zip(u_prev, self._accel_step)):
            low = p - step
            high = p + step
            if self._yields:
                # The acceleration interval gives way where it misses [lower, upper].
                if high < lower[k]:
                    high = lower[k]
                    yielded = True
                elif low > upper[k]:
                    low = upper[k]
                    yielded = True
            if low > lower[k]:
                lower[k] = low
            if high < upper[k]:
                upper[k] = high
        return lower, upper, yielded

    def _filter_row(
        self,
        q: np.ndarray,
        ql: list[float],
        u_ref: np.ndarray,
        r: list[float],
        u_prev: np.ndarray | None,
        u_prev_list: list[float] | None,
    ) -> tuple[np.ndarray, FilterStatus]:
        """Filter validated, finite inputs (each as an array and as a list); returns ``(u, status)``
        and never raises for a bad row."""
        if not self.enabled:
            return self.command.clip_to_joint_velocity_limits(q, u_ref), FilterStatus.OK
        lower, upper, yielded = self._command_bounds(ql, u_prev_list)
        success = _ACCELERATION_RELAXED if yielded else _OK

        # Base rows: the world-frame slide velocities R(yaw) [vx, vy] within the actuator ranges.
        yaw = ql[self._i_yaw]
        if yaw != self._yaw:
            # The filter's own copy of S(q) (only the base block depends on q) and the base rows.
            c, s = math.cos(yaw), math.sin(yaw)
            S, G, ix, iy = self._S, self.qp.G, self._i_x, self._i_y
            S[ix, 0], S[ix, 1], S[iy, 0], S[iy, 1] = c, -s, s, c
            G[0, 0], G[0, 1], G[1, 0], G[1, 1] = c, -s, s, c
            G[2, 0], G[2, 1], G[3, 0], G[3, 1] = -c, s, -s, -c
            self.qp.G_changed = True
            self._yaw, self._cos, self._sin = yaw, c, s
        c, s = self._cos, self._sin
        vx, vy = c * r[0] - s * r[1], s * r[0] + c * r[1]
        vx_lo, vx_hi, vy_lo, vy_hi = self._base_v
        tol = _FEASIBILITY_TOL
        feasible = vx_lo - tol <= vx <= vx_hi + tol and vy_lo - tol <= vy <= vy_hi + tol
        if feasible:
            for lo, x, hi in zip(lower, r, upper):
                if not lo - tol <= x <= hi + tol:
                    feasible = False
                    break
        if self._row_limits:
            self._state.update(q, u_prev)
            start = 0
            for limit in self._row_limits:
                stop = start + limit.num_rows
                limit.compute_qp_inequalities(self._state, self._G_extra[start:stop], self._h_extra[start:stop])
                start = stop
            self.qp.G_changed = True
            if feasible and float(np.maximum.reduce(self._G_extra @ u_ref - self._h_extra)) > tol:
                feasible = False
        if feasible:
            return u_ref.copy(), success
        if any(map(operator.gt, lower, upper)):
            return np.zeros(COMMAND_DIM), _INFEASIBLE

        # The QP: H = B^T B, g = -H u_ref; bounds as computed; the base rows' h is constant.
        qp = self.qp
        J = pin.computeFrameJacobian(self.robot.model, self.robot.data, q, self._frame_id, LOCAL_WORLD_ALIGNED)
        B = self._B
        Ju = B[:6]
        np.dot(J, self._S, out=Ju)
        Ju[self._weighted_rows] *= self._row_scale
        np.dot(B.T, B, out=qp.H)
        np.dot(qp.H, u_ref, out=qp.g)
        np.negative(qp.g, out=qp.g)
        qp.lower[:] = lower
        qp.upper[:] = upper
        u = solve_or_none(self._solver, qp)
        if u is None:
            daqp_infeasible = isinstance(self._solver, DaqpDirect) and self._solver.last_exitflag == DAQP_INFEASIBLE
            return np.zeros(COMMAND_DIM), _INFEASIBLE if daqp_infeasible else _SOLVER_FAILED
        return u, success


def _check_shape(array: np.ndarray | None, size: int, name: str) -> None:
    """ValueError naming ``name`` if ``array`` (when given) does not have shape ``(size,)``."""
    if array is not None and array.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {array.shape}")
