r"""The safety filter: a whole-body QP between any controller's velocity references and the actuators.

Per robot, the reference and the output are the 5-D command of
:class:`~.command_space.BaseFrameCommand`, ``u = [base v_x, base v_y (base frame),
arm_lift rate, arm_flex rate, wrist_flex rate]``; base yaw rate is not commanded (held at
zero, so the yaw-rate limit holds trivially) and the fingers are outside the QP (the gripper
torque bypasses it). The filter solves, for every robot of the batch,

.. math::

    \min_u\ \tfrac12 (u - r)^T H (u - r), \qquad H = J_u^T W_\nu J_u + W_u
    \quad\text{s.t.}\quad
    \begin{cases}
      l \le u \le h & \text{actuator velocity, joint position (braking-aware), acceleration}\\
      \|(u_0, u_1)\| \le v_{max} & \text{base planar speed, base frame (polygon rows)}\\
      -n^T J_{p,i} u \le \beta_n(n^T p_i - o) & \text{table half-space, every guard point } i\\
      -\hat n^T P J_{p} u \le \beta_b(\sigma (d - d_{min})) & \text{optional keep-out}
    \end{cases}

with :math:`r` the reference, its base part scaled into the speed circle first (both axes
together, direction kept). The box is :class:`~.limits.JointVelocityLimit` (the base's per-axis
bound :math:`|u_{0,1}| \le v_{max}` included), :class:`~.limits.JointPositionLimit` (braking
form, on the arm servos' position targets where the caller gives them) and
:class:`~.limits.AccelerationLimit` :math:`|u - u_{prev}| \le a\,dt`; the speed circle is the
inscribed polygon of :class:`~.limits.PlanarSpeedLimit` with a vertex on the direction of the
box-constrained optimum (the polygon is inside the circle whatever its orientation; this one
binds only where that optimum leaves the circle); the other rows are
:class:`~.limits.HalfSpaceLimit` and :class:`~.limits.KeepOutLimit`. The docstrings of the
limits give each row's viability argument: from a state the filter produced, the next QP is feasible
under the acceleration limit. The tests' reference implementation (``tests/reference_qp.py``)
composes exactly this QP from those generic pieces (Pinocchio kinematics, the configured solver);
a test holds the batched filter to it.

What can touch the table is guarded: the corners of the finger pads and of the palm
(:func:`guard_points`), not only the end-effector site.

**Batched evaluation.** :meth:`SafetyFilter.filter_batch` assembles every robot's QP with
array arithmetic (:mod:`.batch_kinematics` for the positions and Jacobians), then

1. a reference that meets every constraint (within :data:`TOLERANCE`) is the answer, clipped
   into the box (exact pass-through);
2. the others get the box-constrained QP solved by a batched active-set method (block
   principal pivoting on the five components), which also orients the speed polygon; where
   that solution meets the rows, it is the optimum of the full QP (a relaxation's optimum
   that is feasible is optimal);
3. the rest, and any row the active-set method did not settle, go one by one to the general
   QP (DAQP) and, if it is infeasible, down the fallback ladder.

**Fallback ladder** (per row; :class:`FilterStatus` says which rung gave the command):

* ``OK``: the QP above.
* ``SOFTENED``: the QP is infeasible (a contact pushed a guard point below the plane, a servo
  lagged): the table and keep-out rows get slacks :math:`s \ge 0` with the exact penalty
  :math:`\mu \sum s` (``softening_weight``, far above any multiplier), so they are violated
  as little as possible; velocity, position, acceleration and speed limits stay hard.
* ``ACCELERATION_RELAXED``: the box itself is empty (the acceleration window misses the joint
  position/velocity bounds, after a tracking error): each such component is pinned to the
  point of its position/velocity interval nearest to the window (the least acceleration they
  allow), rows softened as above; if the base's window still misses the speed polygon (a
  previous command faster than the speed limit), the base's acceleration limit is dropped too.
* ``BRAKED``: no QP solution at all (solver failure): every component decelerates towards
  zero at its acceleration limit (the base radially, keeping its direction), which keeps the
  acceleration and velocity limits.

A rung is used only when the ones above it have no solution, so no fallback breaks a limit
that a gentler rung would have kept.

**Two backends** (``SafetyFilterConfig.backend``) evaluate steps 1 and 2 and the assembly:
``"compiled"`` (the default), the numba kernel :func:`.kernels.filter_rows`, one compiled call
for the whole batch (the single-robot :meth:`SafetyFilter.filter` calls it directly, without
the batch path's array bookkeeping), and ``"numpy"``, the array arithmetic of this module,
kept as the reference the tests hold the kernel to (same statuses, commands equal to 1e-9;
they differ by rounding only). Step 3 is the same Python code (DAQP) for both.

**One tolerance.** :data:`TOLERANCE` (in m/s and rad/s): a reference whose excess over any
constraint is below it is clipped (box) or accepted (rows), not solved, and not counted as an
intervention; above it, it is solved and counted.

Bad input:

* :meth:`SafetyFilter.filter` (one robot) raises ``ValueError`` for a wrong-shaped or
  non-finite ``q``, ``u_ref`` or ``u_prev``.
* :meth:`SafetyFilter.filter_batch` raises ``ValueError`` only for wrong *shapes*; a row with
  a non-finite reference, previous command or configuration gets status
  ``INVALID_REFERENCE`` / ``INVALID_STATE`` and the braking command (zero without a finite
  previous command), so one bad environment does not poison the batch.

With ``enabled=False`` the reference is only clipped to the actuator ranges (arm components)
and the base speed circle (direction kept).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

from hybrid_transport.kinematics import kernels
from hybrid_transport.kinematics.batch_kinematics import BACKENDS, BatchKinematics, BodyPoint
from hybrid_transport.kinematics.command_space import BaseFrameCommand
from hybrid_transport.kinematics.limits import UNBOUNDED, HalfSpaceLimit, KeepOutLimit, PlanarSpeedLimit, braking_speed
from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, QuadraticProgram, make_solver, solve_or_none
from hybrid_transport.kinematics.robot_model import ARM_JOINTS, BASE_FRAME, BASE_JOINTS, EE_FRAME, RobotModel

COMMAND_DIM = 5

#: Iteration cap of the batched box QP's pivoting (:func:`solve_box_qp`).
BOX_QP_ITERATIONS = 12

#: The filter's one tolerance (m/s, rad/s): see the module docstring.
TOLERANCE = 1e-9

#: Geoms whose corners are kept above the table (finger pads and palm of the HSR-like hand).
GUARD_GEOMS = ("hand_l_pad", "hand_r_pad", "palm")


class FilterStatus(enum.IntEnum):
    """Per-row outcome: the rung of the fallback ladder that gave the command (module docstring)."""

    OK = 0
    SOFTENED = 1
    ACCELERATION_RELAXED = 2
    BRAKED = 3
    INVALID_REFERENCE = 4  # batch only: non-finite u_ref or u_prev (braking command)
    INVALID_STATE = 5  # batch only: non-finite q (braking command)


_STATUSES = tuple(FilterStatus)  # by value
# Stand-ins for an argument not given, for the kernel (zero rows).
_NO_ROWS, _NO_ROWS_3, _NO_ROWS_5 = np.zeros(0), np.zeros((0, 3)), np.zeros((0, COMMAND_DIM))


def guard_points(robot: RobotModel, geoms: tuple[str, ...] = GUARD_GEOMS) -> list[BodyPoint]:
    """The four corners of each box geom's face farthest along its body's ``+z`` (the hand's
    axis, pointing to the fingertips), as points on the geom's body.

    With the hand pointing down, as in every grasp, these are the lowest points of the pads
    and of the palm; they stay the lowest for any hand tilt up to 90 degrees from vertical
    (beyond it the hand points up and the wrist and arm are lower than the hand anyway).
    A box is above a plane exactly when its corners are, so keeping these corners above the
    table keeps the pads and the palm off it.

    Raises:
        ValueError: an unknown geom, or one that is not a box.
    """
    mj = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    points: list[BodyPoint] = []
    for name in geoms:
        gid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            raise ValueError(f"unknown guard geom {name!r} in {robot.mjcf_path}")
        if mj.geom_type[gid] != mujoco.mjtGeom.mjGEOM_BOX:
            raise ValueError(f"guard geom {name!r} must be a box")
        body = mj.body(int(mj.geom_bodyid[gid])).name
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, mj.geom_quat[gid])
        rot = rot.reshape(3, 3)
        size = mj.geom_size[gid]
        signs_of_corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)
        corners = [rot @ (size * np.array(signs)) for signs in signs_of_corners]
        far = max(c[2] for c in corners)
        for corner in corners:
            if corner[2] >= far - 1e-12:
                points.append(BodyPoint(body, tuple(float(x) for x in mj.geom_pos[gid] + corner)))
    return points


@dataclass(frozen=True)
class HalfSpaceConfig:
    """Keep the guard points of ``geoms`` in ``normal . p >= offset`` (:class:`~.limits.HalfSpaceLimit`).

    ``offset`` is the default; the environment passes its table top plus its clearance per row.
    ``share`` is :math:`\rho`, the part of each point's normal acceleration capacity the braking
    form counts on (the rest is the viability reserve).
    """

    geoms: tuple[str, ...] = GUARD_GEOMS
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    offset: float = 0.0
    gain: float = 1.0
    share: float = 0.1


@dataclass(frozen=True)
class KeepOutConfig:
    """Keep ``frame`` at least ``distance`` from a per-call point (:class:`~.limits.KeepOutLimit`).

    ``share`` of the gap is this robot's (the partner brakes in the rest); ``deceleration``
    ``None`` takes half the base's acceleration limit.
    """

    frame: str = BASE_FRAME
    distance: float = 0.6
    planar: bool = True
    gain: float = 1.0
    share: float = 0.5
    deceleration: float | None = None


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Weights and limits of the safety filter.

    Attributes:
        frame: the frame whose twist the filter keeps (the end-effector).
        twist_weight: weights of the squared twist error ``[v (m/s); w (rad/s)]``; the default
            weighs 1 rad/s like 0.2 m/s.
        joint_weight: weight(s) of the squared command error (``> 0``: keeps the QP strictly convex).
        max_acceleration: per command component (m/s^2 for the base and lift, rad/s^2 for flex, wrist).
        base_speed: the base's planar speed limit (m/s, base frame); ``None``: the base slide
            actuators' range (the HSR's 0.22 m/s).
        base_speed_sides: sides of the inscribed polygon that expresses the speed limit.
        position_gain: :math:`\\alpha` of :class:`~.limits.JointPositionLimit`.
        position_margin: distance kept from each joint limit (m or rad).
        softening_weight: :math:`\\mu`, the exact-penalty weight of the ``SOFTENED`` rung.
        solver: solver of the general QP (:data:`~.qp.SOLVERS`).
        half_space: optional table half-space for the guard points.
        keep_out: optional keep-out distance from a point given per call.
        backend: ``"compiled"`` (numba kernels) or ``"numpy"`` (the reference array path), module docstring.
    """

    frame: str = EE_FRAME
    twist_weight: tuple[float, ...] = (1.0, 1.0, 1.0, 0.04, 0.04, 0.04)
    joint_weight: float | tuple[float, ...] = 0.01
    max_acceleration: tuple[float, ...] = (0.5, 0.5, 0.4, 2.5, 3.0)
    base_speed: float | None = None
    base_speed_sides: int = 12
    position_gain: float = 0.95
    position_margin: float = 0.0
    softening_weight: float = 1e3
    solver: str = DEFAULT_SOLVER
    half_space: HalfSpaceConfig | None = None
    keep_out: KeepOutConfig | None = None
    backend: str = "compiled"

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if np.any(np.asarray(self.joint_weight, dtype=float) <= 0.0):
            raise ValueError(f"joint_weight must be > 0, got {self.joint_weight!r}")
        if len(self.max_acceleration) != COMMAND_DIM:
            raise ValueError(f"max_acceleration needs {COMMAND_DIM} entries, got {self.max_acceleration!r}")
        if not all(a > 0.0 for a in self.max_acceleration):
            raise ValueError(f"max_acceleration must be > 0, got {self.max_acceleration!r}")
        if self.base_speed is not None and not self.base_speed > 0.0:
            raise ValueError(f"base_speed must be > 0, got {self.base_speed}")
        if not self.softening_weight > 0.0:
            raise ValueError(f"softening_weight must be > 0, got {self.softening_weight}")
        if not 0.0 < self.position_gain <= 1.0:
            raise ValueError(f"position_gain must be in (0, 1], got {self.position_gain}")


@dataclass(slots=True)
class FilterResult:
    """One robot's filtered command."""

    u: np.ndarray
    status: FilterStatus
    intervened: bool


@dataclass
class BatchFilterResult:
    """A batch of filtered commands: ``u`` ``(M, 5)``, ``status`` ``(M,)`` (:class:`FilterStatus` values),
    ``intervened`` ``(M,)``."""

    u: np.ndarray
    status: np.ndarray
    intervened: np.ndarray


@dataclass
class FilterCounters:
    """Running totals since construction or :meth:`SafetyFilter.reset_counters` (one per robot-call)."""

    calls: int = 0
    interventions: int = 0
    by_status: dict[FilterStatus, int] = field(default_factory=lambda: {s: 0 for s in FilterStatus})


def solve_box_qp(
    H: np.ndarray, r: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_iterations: int = BOX_QP_ITERATIONS
) -> tuple[np.ndarray, np.ndarray]:
    r"""Batched :math:`\min_u \tfrac12 (u - r)^T H (u - r)` s.t. ``lower <= u <= upper``
    (``H`` ``(M, n, n)`` positive definite; ``r``, ``lower``, ``upper`` ``(M, n)``).

    Block principal pivoting, all rows at once: guess which components sit at which bound
    (start: where ``r`` is outside), solve the free components' stationarity
    :math:`H_{FF}(u_F - r_F) = -H_{FA}(u_A - r_A)` (the fixed ones at their bounds), then fix
    the free components that left their bounds and free the fixed ones whose multiplier
    :math:`\nabla_i = (H(u - r))_i` has the wrong sign (:math:`\nabla_i \ge 0` at a lower
    bound, :math:`\le 0` at an upper one); repeat until neither happens, which is the KKT
    point, *the* minimiser of the strictly convex QP. Returns ``(u, settled)``; a row not
    settled within ``max_iterations`` (pivoting can cycle in degenerate cases) is for the
    caller's general QP.
    """
    M, n = r.shape
    u = np.clip(r, lower, upper)
    settled = np.zeros(M, dtype=bool)
    eye = np.eye(n)
    rows = np.arange(M)
    # The rows still pivoting, as their own arrays (re-indexed only when some settle).
    H_, r_, lo_, hi_ = H, r, lower, upper
    at_lower, at_upper = r < lower, r > upper
    Hr = (H @ r[:, :, None])[:, :, 0]
    for _ in range(max_iterations):
        fixed = at_lower | at_upper
        K = np.where(fixed[:, :, None], eye, H_)
        b = np.where(at_lower, lo_, np.where(at_upper, hi_, Hr))
        x = np.linalg.solve(K, b[:, :, None])[:, :, 0]
        grad = (H_ @ (x - r_)[:, :, None])[:, :, 0]
        low, high = ~fixed & (x < lo_), ~fixed & (x > hi_)
        wrong_low, wrong_high = at_lower & (grad < 0.0), at_upper & (grad > 0.0)
        done = ~(low | high | wrong_low | wrong_high).any(axis=1)
        if done.all():
            u[rows] = x
            settled[rows] = True
            break
        u[rows[done]] = x[done]
        settled[rows[done]] = True
        keep = ~done
        rows = rows[keep]
        at_lower = (at_lower[keep] & ~wrong_low[keep]) | low[keep]
        at_upper = (at_upper[keep] & ~wrong_high[keep]) | high[keep]
        H_, r_, lo_, hi_, Hr = H_[keep], r_[keep], lo_[keep], hi_[keep], Hr[keep]
    return np.clip(u, lower, upper), settled


class SafetyFilter:
    """Filter 5-D velocity references of one robot kind through the whole-body QP (module docstring).

    Args:
        robot: the robot model.
        enabled: ``False`` passes references through, clipped to the actuator ranges only.
        dt: control period (s): commands are held this long.
        config: weights and limits (:class:`SafetyFilterConfig`).

    Raises:
        ValueError: a non-positive ``dt``, an empty joint range after the margin, or a base
            acceleration too small for the speed polygon to be viable.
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
        self._a_dt = self.max_acceleration * self.dt

        base = [robot.joint_index(name) for name in BASE_JOINTS]
        arm = [robot.joint_index(name) for name in ARM_JOINTS]
        self._i_yaw = base[2]
        self._arm = arm
        v_base = float(
            min(robot.v_upper[base[0]], -robot.v_lower[base[0]], robot.v_upper[base[1]], -robot.v_lower[base[1]])
        )
        self.base_speed = float(cfg.base_speed) if cfg.base_speed is not None else v_base
        if not math.isfinite(self.base_speed):
            raise ValueError("base_speed must be given when the base slides have no velocity limit")
        self.speed_limit = PlanarSpeedLimit(self.command, self.base_speed, cfg.base_speed_sides)
        slack = self.base_speed - self.speed_limit.inradius
        if min(self._a_dt[0], self._a_dt[1]) < slack:
            raise ValueError(
                f"base acceleration {min(self.max_acceleration[:2])} m/s^2 cannot reach the "
                f"{cfg.base_speed_sides}-sided speed polygon in one step (needs >= {slack / self.dt:.3f}); "
                "raise base_speed_sides"
            )

        def finite(x: np.ndarray) -> np.ndarray:
            return np.clip(x, -UNBOUNDED, UNBOUNDED)

        self._v_lower = np.concatenate([[-self.base_speed] * 2, finite(robot.v_lower[arm])])
        self._v_upper = np.concatenate([[self.base_speed] * 2, finite(robot.v_upper[arm])])
        margin = cfg.position_margin
        self._q_lower = robot.q_lower[arm] + margin
        self._q_upper = robot.q_upper[arm] - margin
        if not np.all(self._q_lower < self._q_upper):
            raise ValueError(f"position_margin {margin} leaves an empty arm joint range")
        self._gain_dt = cfg.position_gain / self.dt
        # Braking parameters of the arm's upper then lower position bounds, (6,).
        self._brake_a_dt = np.tile(self._a_dt[2:], 2)
        self._brake_scale = 2.0 * cfg.position_gain / (self._brake_a_dt * self.dt)
        self._brake_return = np.tile(np.minimum(self._v_upper[2:], -self._v_lower[2:]), 2)

        # Cost weights.
        self._sqrt_twist_weight = np.sqrt(np.asarray(cfg.twist_weight, dtype=float))
        self._joint_weight_matrix = np.diag(np.broadcast_to(np.asarray(cfg.joint_weight, dtype=float), (COMMAND_DIM,)))

        # Points: the cost frame, the guard points, the keep-out frame.
        points = [BodyPoint(cfg.frame)]
        self.guard_points: list[BodyPoint] = []
        self.half_space: HalfSpaceLimit | None = None
        if cfg.half_space is not None:
            hs = cfg.half_space
            self.guard_points = guard_points(robot, hs.geoms)
            self.half_space = HalfSpaceLimit(
                robot,
                [(p.frame, p.offset) for p in self.guard_points],
                hs.normal,
                hs.offset,
                hs.gain,
                self.max_acceleration,
                hs.share,
                self.command,
            )
            points += self.guard_points
        self.keep_out: KeepOutLimit | None = None
        if cfg.keep_out is not None:
            ko = cfg.keep_out
            decel = ko.deceleration if ko.deceleration is not None else 0.5 * float(min(self.max_acceleration[:2]))
            self.keep_out = KeepOutLimit(
                robot, ko.frame, ko.distance, planar=ko.planar, gain=ko.gain, deceleration=decel, share=ko.share
            )
            points.append(BodyPoint(ko.frame))
        self._kinematics = BatchKinematics(robot, points)
        self._columns = [
            robot.model.joints[robot.model.getJointId(name)].idx_v for name in (*BASE_JOINTS[:2], *ARM_JOINTS)
        ]
        self._n_guard = len(self.guard_points)
        self._n_soft = self._n_guard + (1 if self.keep_out is not None else 0)
        self._n_rows = self.speed_limit.num_rows + self._n_soft

        # General QP (rung OK) and softened QP (slack per soft row), solved one row at a time.
        self._qp = QuadraticProgram(COMMAND_DIM, self._n_rows)
        self._solver = make_solver(cfg.solver, COMMAND_DIM, self._n_rows)
        n_soft = COMMAND_DIM + self._n_soft
        self._soft_qp = QuadraticProgram(n_soft, self._n_rows)
        self._soft_solver = make_solver(cfg.solver, n_soft, self._n_rows)
        self._soft_qp.lower[COMMAND_DIM:] = 0.0
        self._soft_qp.g[COMMAND_DIM:] = cfg.softening_weight
        self._soft_qp.H_diagonal[COMMAND_DIM:] = 1e-6  # keeps H positive definite; negligible next to the penalty
        k = self.speed_limit.num_rows
        self._soft_qp.G[k:, COMMAND_DIM:] = -np.eye(self._n_soft)
        self._box_qp = QuadraticProgram(COMMAND_DIM, 0)
        self._box_solver = make_solver(cfg.solver, COMMAND_DIM, 0)
        self.counters = FilterCounters()
        self._compiled = cfg.backend == "compiled"
        self._constants = self._pack_constants()
        self._scratch: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------------ public API
    def filter(
        self,
        q: npt.ArrayLike,
        u_ref: npt.ArrayLike,
        u_prev: npt.ArrayLike | None = None,
        *,
        half_space_offset: float | None = None,
        keep_out_point: npt.ArrayLike | None = None,
        position_targets: npt.ArrayLike | None = None,
    ) -> FilterResult:
        """Filter one robot's reference (:meth:`filter_batch` with one row).

        Args:
            q: the robot's joint configuration ``(8,)``.
            u_ref: the reference command ``(5,)``.
            u_prev: the previous command sent ``(5,)``; ``None`` (first step) disables the
                acceleration limit for this call.
            half_space_offset: this call's half-space offset (default: the configured one).
            keep_out_point: this call's keep-out point ``(3,)``, robot origin frame (``None``: no keep-out).
            position_targets: the arm joints' servo position targets ``(3,)`` (``None``: ``q``'s).

        Raises:
            ValueError: wrong shape or non-finite ``q``, ``u_ref``, ``u_prev``, ``keep_out_point``
                or ``position_targets``.
        """
        if self._compiled:
            contiguous = np.ascontiguousarray  # the kernel's arguments (any shape here: checked next)
            q_a, ref_a = contiguous(q, dtype=float), contiguous(u_ref, dtype=float)
            prev_a = _NO_ROWS if u_prev is None else contiguous(u_prev, dtype=float)
            targets_a = _NO_ROWS if position_targets is None else contiguous(position_targets, dtype=float)
            point_a = _NO_ROWS if keep_out_point is None else contiguous(keep_out_point, dtype=float)
            shapes_fit = (
                q_a.shape == (self.robot.nq,) and ref_a.shape == (COMMAND_DIM,)
                and (u_prev is None or prev_a.shape == (COMMAND_DIM,))
                and (position_targets is None or targets_a.shape == (len(ARM_JOINTS),))
                and (keep_out_point is None or point_a.shape == (3,))
            )
            offset = math.nan if half_space_offset is None else float(half_space_offset)
            if shapes_fit and (half_space_offset is None or math.isfinite(offset)):
                u = np.empty(COMMAND_DIM)
                code, intervened = kernels.filter_one(
                    q_a, ref_a, prev_a, offset, point_a, targets_a, *self._constants, u
                )
                if 0 <= code < kernels.STATUS_INVALID_REFERENCE:
                    counters = self.counters
                    counters.calls += 1
                    counters.interventions += intervened
                    status = _STATUSES[code]
                    counters.by_status[status] += 1
                    return FilterResult(u, status, intervened)
                # else: a non-finite argument (the checks below raise) or a row for the general QP (the batch call)
        self._validate_single(q, u_ref, u_prev, half_space_offset, keep_out_point, position_targets)
        batch = self.filter_batch(
            np.asarray(q, dtype=float)[None],
            np.asarray(u_ref, dtype=float)[None],
            None if u_prev is None else np.asarray(u_prev, dtype=float)[None],
            half_space_offsets=None if half_space_offset is None else np.array([half_space_offset]),
            keep_out_points=None if keep_out_point is None else np.asarray(keep_out_point, dtype=float)[None],
            position_targets=None if position_targets is None else np.asarray(position_targets, dtype=float)[None],
        )
        return FilterResult(batch.u[0], FilterStatus(int(batch.status[0])), bool(batch.intervened[0]))

    def _validate_single(self, q, u_ref, u_prev, half_space_offset, keep_out_point, position_targets) -> None:
        """:meth:`filter`'s argument checks, in its documented order (raises ``ValueError``)."""
        arrays = {"q": (q, self.robot.nq), "u_ref": (u_ref, COMMAND_DIM), "u_prev": (u_prev, COMMAND_DIM)}
        if position_targets is not None:
            arrays["position_targets"] = (position_targets, len(ARM_JOINTS))
        if keep_out_point is not None:
            arrays["keep_out_point"] = (keep_out_point, 3)
        for name, (value, size) in arrays.items():
            if value is None:
                continue
            a = np.asarray(value, dtype=float)
            if a.shape != (size,):
                raise ValueError(f"{name} must have shape ({size},), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite, got {a}")
        if half_space_offset is not None and not math.isfinite(half_space_offset):
            raise ValueError(f"half_space_offset must be finite, got {half_space_offset}")

    def filter_batch(
        self,
        q: npt.ArrayLike,
        u_ref: npt.ArrayLike,
        u_prev: npt.ArrayLike | None = None,
        *,
        half_space_offsets: npt.ArrayLike | None = None,
        keep_out_points: npt.ArrayLike | None = None,
        position_targets: npt.ArrayLike | None = None,
    ) -> BatchFilterResult:
        """Filter ``M`` robots' references in one batched evaluation; never raises for a single row.

        Args:
            q: ``(M, 8)`` configurations.
            u_ref: ``(M, 5)`` references.
            u_prev: ``(M, 5)`` previous commands, or ``None`` (no acceleration limit).
            half_space_offsets: ``(M,)`` per-row half-space offsets (default: the configured one).
            keep_out_points: ``(M, 3)`` per-row keep-out points in each robot's origin frame
                (rows of NaN: no keep-out for that row).
            position_targets: ``(M, 3)`` the arm joints' servo position targets (``ARM_JOINTS``
                order), which the braking-aware position bounds then read instead of the measured
                joints: a velocity servo integrates its command exactly into its target, so the
                bounds are exactly viable on it (non-finite rows: the measured joints).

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
        targets = None if position_targets is None else np.asarray(position_targets, dtype=float)
        if targets is not None and targets.shape != (M, len(ARM_JOINTS)):
            raise ValueError(f"position_targets must have shape ({M}, {len(ARM_JOINTS)}), got {targets.shape}")

        if self._compiled:
            u, status, intervened = self._compiled_rows(q_arr, ref, prev, offsets, points, targets)
        else:
            u, status, intervened = self._numpy_rows(q_arr, ref, prev, offsets, points, targets)
        self.counters.calls += M
        self.counters.interventions += int(np.count_nonzero(intervened))
        for s, n in enumerate(np.bincount(status, minlength=len(FilterStatus)).tolist()):
            if n:
                self.counters.by_status[FilterStatus(s)] += n
        return BatchFilterResult(u, status, intervened)

    def reset_counters(self) -> None:
        """Zero the running totals."""
        self.counters = FilterCounters()

    def scale_to_speed_limit(self, u: np.ndarray) -> np.ndarray:
        """``u`` ``(M, 5)`` with each base velocity scaled into the speed circle (direction kept)."""
        out = np.array(u, dtype=float)
        speed = np.hypot(out[:, 0], out[:, 1])
        over = speed > self.base_speed
        out[over, :2] *= (self.base_speed / speed[over])[:, None]
        return out

    # -------------------------------------------------------------------------- internals
    def _brake(self, prev: np.ndarray) -> np.ndarray:
        """Every component towards zero at its acceleration limit; the base radially (direction kept)."""
        out = prev - np.clip(prev, -self._a_dt, self._a_dt)
        speed = np.hypot(prev[:, 0], prev[:, 1])
        a_b = min(self._a_dt[0], self._a_dt[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            factor = np.where(speed > a_b, 1.0 - a_b / speed, 0.0)
        out[:, :2] = prev[:, :2] * factor[:, None]
        return out

    def _numpy_rows(
        self,
        q_arr: np.ndarray,
        ref: np.ndarray,
        prev: np.ndarray | None,
        offsets: np.ndarray | None,
        points: np.ndarray | None,
        targets: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The batch by the numpy backend: ``(u, status, intervened)``."""
        M = q_arr.shape[0]
        u = np.zeros((M, COMMAND_DIM))
        status = np.full(M, FilterStatus.OK, dtype=np.int8)
        valid_state = np.all(np.isfinite(q_arr), axis=1)
        valid_ref = np.all(np.isfinite(ref), axis=1)
        valid_prev = np.ones(M, dtype=bool) if prev is None else np.all(np.isfinite(prev), axis=1)
        valid_ref &= valid_prev
        status[~valid_ref] = FilterStatus.INVALID_REFERENCE
        status[~valid_state] = FilterStatus.INVALID_STATE
        invalid = ~(valid_state & valid_ref)
        if prev is not None and invalid.any():
            braking = invalid & valid_prev
            u[braking] = self._brake(prev[braking])
        rows = np.flatnonzero(~invalid)
        if len(rows):
            sub = slice(None) if len(rows) == M else rows
            default_offset = self.half_space.offset if self.half_space is not None else 0.0
            if offsets is None:
                row_offsets = np.full(len(rows), default_offset)
            else:
                row_offsets = np.nan_to_num(offsets[sub], nan=default_offset)
            u[sub], status[sub] = self._filter_rows(
                q_arr[sub],
                ref[sub],
                None if prev is None else prev[sub],
                row_offsets,
                None if points is None else points[sub],
                None if targets is None else targets[sub],
            )
        with np.errstate(invalid="ignore"):
            intervened = ~(np.max(np.abs(u - ref), axis=1) <= TOLERANCE)
        intervened |= status != FilterStatus.OK
        return u, status, intervened

    def _compiled_rows(
        self,
        q_arr: np.ndarray,
        ref: np.ndarray,
        prev: np.ndarray | None,
        offsets: np.ndarray | None,
        points: np.ndarray | None,
        targets: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The batch by the compiled backend (:func:`.kernels.filter_rows`, then the rows it leaves
        pending): ``(u, status, intervened)``."""
        prev_a = _NO_ROWS_5 if prev is None else np.ascontiguousarray(prev)
        u, status, intervened, scratch = self._outputs(q_arr.shape[0])
        pending = kernels.filter_rows(
            np.ascontiguousarray(q_arr), np.ascontiguousarray(ref), prev_a,
            _NO_ROWS if offsets is None else np.ascontiguousarray(offsets),
            _NO_ROWS_3 if points is None else np.ascontiguousarray(points),
            _NO_ROWS_3 if targets is None else np.ascontiguousarray(targets),
            *self._constants, False, u, status, intervened, scratch,
        )
        if pending:
            for i in np.flatnonzero(status < 0).tolist():
                self._finish_pending(i, u, status, intervened, scratch, ref, prev_a)
        return u, status, intervened

    def _outputs(self, M: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fresh ``u``, ``status``, ``intervened`` for ``M`` rows and this filter's scratch for them (reused)."""
        scratch = self._scratch.get(M)
        if scratch is None:
            scratch = self._scratch[M] = np.empty((M, kernels.scratch_width(self._n_rows)))
        return np.empty((M, COMMAND_DIM)), np.empty(M, dtype=np.int8), np.empty(M, dtype=bool), scratch

    def _finish_pending(
        self, i: int, u: np.ndarray, status: np.ndarray, intervened: np.ndarray, scratch: np.ndarray,
        ref: np.ndarray, prev: np.ndarray,
    ) -> None:
        """Row ``i`` that :func:`.kernels.filter_rows` left pending, finished in place: the box QP by the
        general solver where the pivoting did not settle (then the row check), the ladder where needed."""
        row, K = scratch[i], self.speed_limit.num_rows
        r, H = row[kernels.SCRATCH_R : kernels.SCRATCH_R + 5], row[kernels.SCRATCH_H : kernels.SCRATCH_H + 25]
        H = H.reshape(COMMAND_DIM, COMMAND_DIM)
        lower, upper = row[kernels.SCRATCH_LOWER : kernels.SCRATCH_LOWER + 5], row[kernels.SCRATCH_UPPER :][:5]
        lower0, upper0 = row[kernels.SCRATCH_LOWER0 :][:5], row[kernels.SCRATCH_UPPER0 :][:5]
        h_col = kernels.scratch_h(self._n_rows)
        G, h = row[kernels.SCRATCH_G : h_col].reshape(self._n_rows, COMMAND_DIM), row[h_col:]
        if status[i] == kernels.PENDING_BOX:  # pivoting cycled: the general solver settles the box QP
            qp = self._box_qp
            qp.H[:], qp.g[:], qp.lower[:], qp.upper[:] = H, -(H @ r), lower, upper
            x = solve_or_none(self._box_solver, qp)
            if x is not None:
                u[i] = np.clip(x, lower, upper)
            G[:K, :2] = self.speed_limit.normals(np.arctan2(u[i, 1], u[i, 0]))
            h[:K] = self.speed_limit.inradius
            status[i] = FilterStatus.OK
            if np.all(G @ u[i] <= h + TOLERANCE):
                intervened[i] = not np.max(np.abs(u[i] - ref[i])) <= TOLERANCE
                return
        u[i], status[i] = self._ladder(
            H, r, lower, upper, lower0, upper0, prev[i] if len(prev) else None, G, h, bool(row[kernels.SCRATCH_CROSSED])
        )
        intervened[i] = status[i] != FilterStatus.OK or not np.max(np.abs(u[i] - ref[i])) <= TOLERANCE

    def _pack_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """The points' tree, the limits and the weights as :func:`.kernels.pack`'s two arrays (the kernel's
        ``TREE_*``, ``F_*`` and ``I_*`` fields)."""
        sides = self.speed_limit.sides
        scalars = np.zeros(14)
        scalars[kernels.S_BASE_SPEED] = self.base_speed
        scalars[kernels.S_GAIN_DT] = self._gain_dt
        scalars[kernels.S_INRADIUS] = self.speed_limit.inradius
        scalars[kernels.S_DT] = self.dt
        scalars[kernels.S_TOLERANCE] = TOLERANCE
        scalars[kernels.S_UNBOUNDED] = UNBOUNDED
        normal, hs_acceleration = np.zeros(3), np.zeros(COMMAND_DIM)
        hs_lower, hs_upper, hs_stopping = np.zeros(COMMAND_DIM), np.zeros(COMMAND_DIM), np.ones(COMMAND_DIM)
        limited_command, limited_joint = np.zeros(0), np.zeros(0)
        if self.half_space is not None:
            hs = self.half_space
            scalars[kernels.S_DEFAULT_OFFSET] = hs.offset
            scalars[kernels.S_HS_GAIN], scalars[kernels.S_HS_SHARE] = hs.gain, hs.share
            normal, hs_acceleration = hs.normal, hs.max_acceleration
            hs_lower, hs_upper, hs_stopping = hs.q_lower, hs.q_upper, hs.stopping
            limited_command = np.flatnonzero(hs.limited_joint >= 0)
            limited_joint = hs.limited_joint[limited_command]
        axes = np.zeros(3)
        if self.keep_out is not None:
            ko = self.keep_out
            a_dt = ko.deceleration * self.dt
            scalars[kernels.S_KO_DISTANCE], scalars[kernels.S_KO_SHARE] = ko.distance, ko.share
            scalars[kernels.S_KO_GAIN_DT], scalars[kernels.S_KO_A_DT] = ko.gain / self.dt, a_dt
            scalars[kernels.S_KO_SCALE] = 2.0 * ko.gain / (a_dt * self.dt)
            axes = ko.axes
        flags = np.zeros(6)
        flags[kernels.G_YAW], flags[kernels.G_ENABLED] = self._i_yaw, self.enabled
        flags[kernels.G_HALF_SPACE], flags[kernels.G_NUM_GUARD] = self.half_space is not None, self._n_guard
        flags[kernels.G_KEEP_OUT], flags[kernels.G_MAX_ITERATIONS] = self.keep_out is not None, BOX_QP_ITERATIONS
        floats = {
            kernels.F_V_LOWER: self._v_lower, kernels.F_V_UPPER: self._v_upper, kernels.F_A_DT: self._a_dt,
            kernels.F_Q_LOWER: self._q_lower, kernels.F_Q_UPPER: self._q_upper,
            kernels.F_BRAKE_A_DT: self._brake_a_dt, kernels.F_BRAKE_SCALE: self._brake_scale,
            kernels.F_BRAKE_RETURN: self._brake_return, kernels.F_SQRT_TWIST: self._sqrt_twist_weight,
            kernels.F_JOINT_WEIGHT: self._joint_weight_matrix,
            kernels.F_PHASES: math.pi / sides * (1.0 + 2.0 * np.arange(sides)),  # PlanarSpeedLimit.normals' angles
            kernels.F_NORMAL: normal, kernels.F_HS_MAX_ACCELERATION: hs_acceleration,
            kernels.F_HS_Q_LOWER: hs_lower, kernels.F_HS_Q_UPPER: hs_upper, kernels.F_HS_STOPPING: hs_stopping,
            kernels.F_KO_AXES: axes, kernels.F_SCALARS: scalars,
        }
        ints = {
            kernels.I_ARM: self._arm, kernels.I_COLUMN_JOINT: self._kinematics.column_joints(self._columns),
            kernels.I_HS_LIMITED_COMMAND: limited_command, kernels.I_HS_LIMITED_JOINT: limited_joint,
            kernels.I_FLAGS: flags,
        }
        tree_floats, tree_ints = self._kinematics.tree_fields  # fields 0.. of each kind, the filter's after them
        return kernels.pack(
            [*tree_floats, *(floats[k] for k in sorted(floats))], [*tree_ints, *(ints[k] for k in sorted(ints))]
        )

    def _filter_rows(
        self,
        q: np.ndarray,
        ref: np.ndarray,
        prev: np.ndarray | None,
        offsets: np.ndarray,
        points: np.ndarray | None,
        targets: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Filter finite rows: ``(u, status)``."""
        M = q.shape[0]
        status = np.zeros(M, dtype=np.int8)
        r = self.scale_to_speed_limit(ref)
        if not self.enabled:
            return np.clip(r, self._v_lower, self._v_upper), status

        # Box: velocity ranges, braking-aware position bounds (arm), acceleration window.
        arm_q = q[:, self._arm]
        if targets is not None:
            arm_q = np.where(np.all(np.isfinite(targets), axis=1)[:, None], targets, arm_q)
        lower0 = np.broadcast_to(self._v_lower, (M, COMMAND_DIM)).copy()
        upper0 = np.broadcast_to(self._v_upper, (M, COMMAND_DIM)).copy()
        gaps = np.concatenate([self._q_upper - arm_q, arm_q - self._q_lower], axis=1)  # (M, 6): up, down
        speeds = braking_speed(gaps, self._gain_dt, self._brake_a_dt, self._brake_scale, self._brake_return)
        np.minimum(upper0[:, 2:], speeds[:, :3], out=upper0[:, 2:])
        np.maximum(lower0[:, 2:], -speeds[:, 3:], out=lower0[:, 2:])
        if prev is None:
            lower, upper = lower0, upper0
        else:
            lower = np.maximum(lower0, prev - self._a_dt)
            upper = np.minimum(upper0, prev + self._a_dt)
        crossed = np.any(lower > upper + TOLERANCE, axis=1)
        upper = np.maximum(upper, lower)  # crossings below the tolerance: clipped

        H, guard_rows, guard_h = self._assemble(q, offsets, points)
        K = self.speed_limit.num_rows

        # 1. pass-through: the reference is in the box and meets the table / keep-out rows (the
        #    speed polygon, with its vertex on the reference's direction, contains it).
        inside = np.all((r >= lower - TOLERANCE) & (r <= upper + TOLERANCE), axis=1)
        if self._n_soft:
            inside &= np.all((guard_rows @ r[:, :, None])[:, :, 0] <= guard_h + TOLERANCE, axis=1)
        u = np.clip(r, lower, upper)
        if inside.all():
            return u, status
        # 2. the box-constrained QP, batched; its optimum fixes the speed polygon's orientation.
        todo = np.flatnonzero(~inside & ~crossed)
        general = crossed.copy()
        if len(todo):
            ub, settled = solve_box_qp(H[todo], r[todo], lower[todo], upper[todo])
            for k in np.flatnonzero(~settled).tolist():  # pivoting cycled: the general solver settles it
                qp, i = self._box_qp, todo[k]
                qp.H[:], qp.g[:], qp.lower[:], qp.upper[:] = H[i], -(H[i] @ r[i]), lower[i], upper[i]
                x = solve_or_none(self._box_solver, qp)
                ub[k] = ub[k] if x is None else np.clip(x, lower[i], upper[i])
            u[todo] = ub
        # Every row of the rows that were solved: the speed polygon, the table and keep-out rows.
        solved = np.flatnonzero(~inside)
        G = np.zeros((len(solved), self._n_rows, COMMAND_DIM))
        h = np.empty((len(solved), self._n_rows))
        G[:, :K, :2] = self.speed_limit.normals(np.arctan2(u[solved, 1], u[solved, 0]))
        h[:, :K] = self.speed_limit.inradius
        G[:, K:], h[:, K:] = guard_rows[solved], guard_h[solved]
        ok = np.all((G @ u[solved][:, :, None])[:, :, 0] <= h + TOLERANCE, axis=1)
        general[solved[~ok]] = True
        # 3. general QP and the fallback ladder, row by row
        for k in np.flatnonzero(general[solved]).tolist():
            i = solved[k]
            u[i], status[i] = self._ladder(
                H[i], r[i], lower[i], upper[i], lower0[i], upper0[i], None if prev is None else prev[i], G[k], h[k],
                crossed[i],
            )
        return u, status

    def _assemble(
        self, q: np.ndarray, offsets: np.ndarray, points: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hessians ``H`` ``(M, 5, 5)`` and the table / keep-out rows ``G`` ``(M, S, 5)``, ``h`` ``(M, S)``."""
        M = q.shape[0]
        positions, linear, angular = self._kinematics.compute(q, self._columns, angular_of=[0])
        # World-slide columns -> base-frame command columns (u_0, u_1) through the yaw.
        c, s = np.cos(q[:, self._i_yaw])[:, None, None], np.sin(q[:, self._i_yaw])[:, None, None]
        jx, jy = linear[..., 0].copy(), linear[..., 1].copy()
        linear[..., 0] = c * jx + s * jy
        linear[..., 1] = c * jy - s * jx
        angular_ee = angular[:, 0]
        ax, ay = angular_ee[..., 0].copy(), angular_ee[..., 1].copy()
        angular_ee[..., 0] = c[:, 0] * ax + s[:, 0] * ay
        angular_ee[..., 1] = c[:, 0] * ay - s[:, 0] * ax
        B = np.concatenate([linear[:, 0], angular_ee], axis=1) * self._sqrt_twist_weight[:, None]
        H = np.swapaxes(B, 1, 2) @ B
        H += self._joint_weight_matrix

        G = np.zeros((M, self._n_soft, COMMAND_DIM))
        h = np.full((M, self._n_soft), UNBOUNDED)
        if self.half_space is not None:
            hs = self.half_space
            P = self._n_guard
            guard = slice(1, 1 + P)
            rates = hs.normal @ linear[:, guard]
            G[:, :P] = -rates
            h[:, :P] = hs.rows(rates, positions[:, guard] @ hs.normal - offsets[:, None], q, self.dt)
        if self.keep_out is not None and points is not None:
            ko = self.keep_out
            delta = ko.axes * (positions[:, -1] - points)
            d = np.linalg.norm(delta, axis=1)
            active = np.isfinite(d) & (d > 0.0)
            if active.any():
                n_hat = delta[active] / d[active, None]
                G[active, -1] = -(n_hat[:, None, :] @ linear[active, -1])[:, 0]
                a_dt = ko.deceleration * self.dt
                h[active, -1] = braking_speed(
                    ko.share * (d[active] - ko.distance), ko.gain / self.dt, a_dt, 2.0 * ko.gain / (a_dt * self.dt)
                )
        return H, G, h

    def _ladder(
        self,
        H: np.ndarray,
        r: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        lower0: np.ndarray,
        upper0: np.ndarray,
        prev: np.ndarray | None,
        G: np.ndarray,
        h: np.ndarray,
        crossed: bool,
    ) -> tuple[np.ndarray, int]:
        """One row through the general QP and, where it has no solution, the fallback ladder."""
        g = -(H @ r)
        if not crossed:
            qp = self._qp
            qp.H[:], qp.g[:], qp.lower[:], qp.upper[:], qp.G[:], qp.h[:] = H, g, lower, upper, G, h
            qp.G_changed = True
            x = solve_or_none(self._solver, qp)
            if x is not None:
                return np.clip(x, lower, upper), FilterStatus.OK
            x = self._softened(H, g, lower, upper, G, h)
            if x is not None:
                return x, FilterStatus.SOFTENED
        if prev is not None:
            # The acceleration window gives way where it misses the position/velocity interval.
            low = np.minimum(prev - self._a_dt, upper0)
            high = np.maximum(prev + self._a_dt, lower0)
            x = self._softened(H, g, np.maximum(lower0, low), np.minimum(upper0, high), G, h)
            if x is None:  # the base's window misses the speed polygon (previous command too fast)
                low[:2], high[:2] = lower0[:2], upper0[:2]
                x = self._softened(H, g, np.maximum(lower0, low), np.minimum(upper0, high), G, h)
            if x is not None:
                return x, FilterStatus.ACCELERATION_RELAXED
            return self._brake(prev[None])[0], FilterStatus.BRAKED
        return np.zeros(COMMAND_DIM), FilterStatus.BRAKED

    def _softened(
        self, H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, G: np.ndarray, h: np.ndarray
    ) -> np.ndarray | None:
        """The QP with a slack on every table / keep-out row (exact penalty), or None."""
        qp, n = self._soft_qp, COMMAND_DIM
        qp.H[:n, :n], qp.g[:n], qp.lower[:n], qp.upper[:n] = H, g, lower, upper
        qp.G[:, :n], qp.h[:] = G, h
        qp.G_changed = True
        x = solve_or_none(self._soft_solver, qp)
        return None if x is None else np.clip(x[:n], lower, upper)
