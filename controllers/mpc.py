r"""Model-predictive controller: the grasp-and-carry plan tracked by a QP over a horizon (DAQP by default).

Every control step, each robot solves, over ``horizon`` periods of length :math:`\Delta t`,

.. math::

    \min_{u_0..u_{N-1}} \sum_{k=1}^{N} w_p \| p_0 + J\,(x_k - x_0) - r_k \|^2
        + w_o\,(\phi_k + \pi)^2 + w_q\,(q_{flex,k} - q_{work})^2
        + \sum_{k=0}^{N-1} w_u \|u_k\|^2 + w_{\Delta} \|u_k - u_{k-1}\|^2

    \text{s.t.}\quad x_{k+1} = x_k + u_k \Delta t,\quad |u_k| \le \bar u,\quad
    |u_k - u_{k-1}| \le \bar a \Delta t,\quad x_{min} + m \le x_k \le x_{max} - m \ \text{(arm joints)}

with :math:`x = (x_b, y_b, q_{lift}, q_{flex}, q_{wrist})` (base position in the robot's current
base frame, so :math:`x_0` has zero base entries), :math:`u` the 5-D command, :math:`p_0` and
:math:`J = J_p S` the end-effector position and its command-space Jacobian from Pinocchio at the
current configuration (the kinematics are linearized each step; no second kinematic model),
:math:`\phi = q_{flex} + q_{wrist}` the hand's pitch (:math:`-\pi`: pointing down; exact, since both
joints turn about the same axis), :math:`u_{-1}` the previous command and :math:`r_k` the plan's
end-effector reference: the target itself for approach, descend and hold, and the target moving on
at the carry velocity (``r_k = p_0 + k\,\delta``) during carry; :math:`q_{work}` is the plan's working
arm pose (``WORKING_ARM_FLEX``, so the base is not driven into the table). The joint limits are softened by one
slack per arm joint and step, penalized by ``slack_weight`` times (slack + slack^2): an exact penalty, no slack is
used unless the limits cannot hold (a start that cannot brake in time), so every start is feasible.

Since :math:`x_k - x_0 = \Delta t \sum_{j<k} u_j`, the QP is condensed to the commands: its Hessian is a constant
part plus :math:`2 w_p \Delta t^2\, K \otimes J^\top J` with :math:`K_{ij} = N - \max(i, j)`, its constraint matrix
is constant, and only the gradient and the bounds depend on the state; all of it is built with numpy, the constant
parts once. Each step solves it and applies :math:`u_0`. With DAQP (the default, exact active set, called directly)
the QP is first solved with hard joint limits and no slack variables (50 variables, 80 rows, the speed limits as
simple bounds); that is the softened QP's solution whenever it is feasible and no joint row's multiplier exceeds
the slack's linear weight, else the softened QP (80 variables, 110 rows) is solved, its slack bounds warm-started
active. The other solvers (osqp, qpoases, proxqp) get the softened QP through ``casadi.conic``. Until issue 32 the
QP was built with ``casadi.Opti('conic')`` (``tests/test_mpc.py`` keeps that formulation and checks that the plans
agree). On one loaded 2-core machine, on the benchmark's inputs interleaved in one run, the Opti form took 7.6 ms
median and the condensed QP 1.0 ms, 231 and 31 times the calibration QP's 33 us
(:func:`hybrid_transport.benchmarks.calibration.reference_qp_solve_us`); ``hybrid-transport bench mpc`` then gave
0.75 ms (25 calibration solves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import daqp
import numpy as np

from controllers.base import RobotController, command_to_action
from controllers.local_view import local_view
from controllers.transport_plan import WORKING_ARM_FLEX, PlanFollowingController, PlanFollowingRobot, PlanParameters
from hybrid_transport.config.schema import bounded, one_of
from hybrid_transport.kinematics import BaseFrameCommand, RobotModel
from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL_WORLD_ALIGNED, VELOCITY_SCALE

STATE_JOINTS = ("base_x", "base_y", "arm_lift_joint", "arm_flex_joint", "wrist_flex_joint")


@dataclass(frozen=True)
class MPCOptions:
    """Options of the ``mpc`` controller (the QP above), as a scenario's ``[controller] options`` gives them."""

    #: periods the QP plans over (50 periods are 250 variables per robot per control step)
    horizon: int = field(default=10, metadata=bounded(1, 50))
    position_weight: float = field(default=1.0, metadata=bounded(0.0, math.inf))
    orientation_weight: float = field(default=0.05, metadata=bounded(0.0, math.inf))
    #: pull of arm_flex towards the working pose (arm near horizontal), so the base is not driven into the table
    posture_weight: float = field(default=0.05, metadata=bounded(0.0, math.inf))
    effort_weight: float = field(default=1e-4, metadata=bounded(0.0, math.inf))
    smoothness_weight: float = field(default=1e-3, metadata=bounded(0.0, math.inf))
    #: per command component: m/s^2 for the base and lift, rad/s^2 for flex and wrist
    max_acceleration: tuple[float, ...] = field(
        default=(0.5, 0.5, 0.4, 2.5, 3.0), metadata=bounded(0.0, math.inf, lo_open=True, length=5)
    )
    #: distance (m or rad) the plan keeps the arm joints from their limits
    joint_margin: float = field(default=0.02, metadata=bounded(0.0, 0.2))
    slack_weight: float = field(default=1e4, metadata=bounded(0.0, math.inf, lo_open=True))
    respect_joint_limits: bool = True
    #: QP solver: DAQP called directly, the others through ``casadi.conic``
    solver: str = field(default="daqp", metadata=one_of("daqp", "osqp", "qpoases", "proxqp"))


#: the default options (frozen, so one shared instance is safe)
DEFAULT_MPC_OPTIONS = MPCOptions()


class TrackingMPC:
    """The horizon QP above, condensed to the commands, built with numpy from (x0, p0, J, u_prev, references).

    The Hessian's constant part, the constraint matrices and the bounds' constant parts are computed once here;
    :meth:`solve` only adds the Jacobian's block (``kron(K, J^T J)``) and the parameter-dependent vectors.
    """

    def __init__(self, robot: RobotModel, dt: float, options: MPCOptions = DEFAULT_MPC_OPTIONS) -> None:
        horizon = options.horizon
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = horizon
        self.dt = dt
        self.options = options
        self.solver = options.solver
        self.respect_joint_limits = bool(options.respect_joint_limits)
        joints = [robot.joint_index(name) for name in STATE_JOINTS]
        self.u_max = np.array([robot.v_upper[j] for j in joints])
        self.a_max = np.asarray(options.max_acceleration, dtype=float)
        x_lo = np.array([-np.inf, -np.inf] + [robot.q_lower[j] + options.joint_margin for j in joints[2:]])
        x_hi = np.array([np.inf, np.inf] + [robot.q_upper[j] - options.joint_margin for j in joints[2:]])
        if not options.respect_joint_limits:  # rely on the safety filter for them, as a learned policy does
            x_lo[2:], x_hi[2:] = -1e3, 1e3
        self.x_lo, self.x_hi = x_lo, x_hi

        n = 5 * horizon  # commands, z = (u_0, ..., u_{N-1}); then 3N slacks, s_k for the arm joints at step k
        self._n, self._ns = n, 3 * horizon
        # After step k (k = 0..N-1), d_k = x - x_0 = dt * sum_{j <= k} u_j, so sum_k d_k' M d_k = dt^2 z' kron(K, M) z
        # with K[i, j] = N - max(i, j) (the steps k >= i, j), and sum_k c' d_k = dt sum_i (N - i) c' u_i.
        steps = np.arange(horizon)
        self._K = (horizon - np.maximum.outer(steps, steps)).astype(float)
        self._remaining = (horizon - steps).astype(float)
        self._pitch = np.array([0.0, 0.0, 0.0, 1.0, 1.0])  # phi = q_flex + q_wrist
        self._flex = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
        difference = np.kron(np.eye(horizon) - np.eye(horizon, k=-1), np.eye(5))  # u_k - u_{k-1}, u_{-1} apart
        arm = dt * np.kron(np.tril(np.ones((horizon, horizon))), np.eye(5))[np.tile(np.arange(5) >= 2, horizon)]
        self._h_const = 2.0 * (
            options.orientation_weight * dt**2 * np.kron(self._K, np.outer(self._pitch, self._pitch))
            + options.posture_weight * dt**2 * np.kron(self._K, np.outer(self._flex, self._flex))
            + options.effort_weight * np.eye(n)
            + options.smoothness_weight * difference.T @ difference
        )
        # Rows: the acceleration bounds (5N), then the arm joints' positions (3N); the speed bounds are simple
        # bounds. The hard QP has these rows alone; the softened one adds the slacks: x_lo - s_k <= x_k[2:] as
        # one row, x_k[2:] <= x_hi + s_k as another, s >= 0 simple bounds.
        self._a_hard = np.vstack([difference, arm])
        slack = np.eye(self._ns)
        self._a_soft = np.vstack([
            np.hstack([difference, np.zeros((n, self._ns))]),
            np.hstack([arm, slack]),
            np.hstack([arm, -slack]),
        ])
        self._accel = np.tile(self.a_max * dt, horizon)
        self._u_bound = np.tile(self.u_max, horizon)
        self._arm_lo, self._arm_hi = np.tile(x_lo[2:], horizon), np.tile(x_hi[2:], horizon)
        # DAQP warm start of the softened QP: the slack bounds s >= 0 start active (DAQP's ACTIVE | LOWER)
        self._soft_sense = np.zeros(2 * n + 3 * self._ns, dtype=np.intc)
        self._soft_sense[n:n + self._ns] = 3
        #: DAQP solves that needed the softened QP (the hard one infeasible or not its solution)
        self.softened_solves = 0
        self._conic = None
        if options.solver != "daqp":
            plugin_options: dict = {"error_on_fail": False, "print_time": False}
            if options.solver == "osqp":
                plugin_options["osqp"] = {
                    "verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000, "polishing": False
                }
            elif options.solver == "qpoases":
                plugin_options["printLevel"] = "none"
            hessian_pattern = np.zeros((n + self._ns, n + self._ns))
            hessian_pattern[:n, :n] = 1.0
            hessian_pattern[n:, n:] = np.eye(self._ns)
            self._h_sparsity = ca.DM(hessian_pattern).sparsity()
            self._h_nonzeros = tuple(np.array(self._h_sparsity.get_triplet()))  # (rows, columns), CasADi's order
            self._a_soft_dm = ca.sparsify(ca.DM(self._a_soft))
            structure = {"h": self._h_sparsity, "a": self._a_soft_dm.sparsity()}
            self._conic = ca.conic("mpc", options.solver, structure, plugin_options)
        self.last_plan: np.ndarray | None = None

    def _objective(self, x0: np.ndarray, p0: np.ndarray, jac: np.ndarray, u_prev: np.ndarray,
                   ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hessian and gradient of the cost over the commands (``1/2 z'Hz + f'z``)."""
        o, dt = self.options, self.dt
        hessian = self._h_const + 2.0 * o.position_weight * dt**2 * np.kron(self._K, jac.T @ jac)
        error = p0[:, None] - ref  # p_k - r_k = (p_0 - r_k) + J (x_k - x_0)
        later = np.cumsum(error[:, ::-1], axis=1)[:, ::-1]  # sum over k >= i
        pitch, flex = self._pitch @ x0 + math.pi, x0[3] - WORKING_ARM_FLEX
        gradient = 2.0 * o.position_weight * dt * (jac.T @ later) + 2.0 * dt * np.outer(
            o.orientation_weight * pitch * self._pitch + o.posture_weight * flex * self._flex, self._remaining)
        gradient = gradient.T.ravel()
        gradient[:5] -= 2.0 * o.smoothness_weight * u_prev
        return hessian, gradient

    def solve(self, x0: np.ndarray, p0: np.ndarray, jac: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The planned commands (5, horizon), column k is u_k.

        With DAQP, the QP is first solved with the joint limits hard (no slack variables); that solution is the
        softened QP's whenever it exists and no joint row's multiplier exceeds the slack's linear weight (the
        exact penalty), else the softened QP is solved. Raises RuntimeError when the solver fails.
        """
        x0, p0, jac, u_prev = (np.asarray(a, dtype=float) for a in (x0, p0, jac, u_prev))
        ref = np.asarray(ref, dtype=float).reshape(3, self.horizon)
        hessian, gradient = self._objective(x0, p0, jac, u_prev, ref)
        n, ns = self._n, self._ns
        accel_lo, accel_hi = -self._accel.copy(), self._accel.copy()
        accel_lo[:5] += u_prev
        accel_hi[:5] += u_prev
        arm_lo, arm_hi = self._arm_lo - np.tile(x0[2:], self.horizon), self._arm_hi - np.tile(x0[2:], self.horizon)
        if self._conic is None:
            upper = np.concatenate([self._u_bound, accel_hi, arm_hi])
            lower = np.concatenate([-self._u_bound, accel_lo, arm_lo])
            z, _, exitflag, info = daqp.solve(hessian, gradient, self._a_hard, upper, lower)
            exact = exitflag == 1 and np.max(np.abs(info["lam"][-ns:]), initial=0.0) <= self.options.slack_weight
            if not exact:
                self.softened_solves += 1
                z, _, exitflag, _ = self._solve_soft_daqp(hessian, gradient, accel_lo, accel_hi, arm_lo, arm_hi)
            if exitflag != 1:
                raise RuntimeError(f"DAQP failed on the MPC's QP (exit flag {exitflag})")
        else:
            full_h, full_g = self._with_slack(hessian, gradient)
            infinite = np.full(ns, np.inf)
            solution = self._conic(
                h=ca.DM(self._h_sparsity, full_h[self._h_nonzeros]), g=full_g, a=self._a_soft_dm,
                lbx=np.concatenate([-self._u_bound, np.zeros(ns)]), ubx=np.concatenate([self._u_bound, infinite]),
                lba=np.concatenate([accel_lo, arm_lo, -infinite]), uba=np.concatenate([accel_hi, infinite, arm_hi]),
            )
            z = np.asarray(solution["x"]).ravel()
        plan = z[:n].reshape(self.horizon, 5).T.copy()
        self.last_plan = plan
        return plan

    def _with_slack(self, hessian: np.ndarray, gradient: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The softened QP's cost: slack_weight * (sum(s) + sum(s^2)) added over the slacks."""
        n, ns, weight = self._n, self._ns, self.options.slack_weight
        full_h = np.zeros((n + ns, n + ns))
        full_h[:n, :n] = hessian
        full_h[n:, n:] = 2.0 * weight * np.eye(ns)
        return full_h, np.concatenate([gradient, np.full(ns, weight)])

    def _solve_soft_daqp(self, hessian, gradient, accel_lo, accel_hi, arm_lo, arm_hi):
        """The softened QP with DAQP: (z, fval, exitflag, info), z the commands then the slacks."""
        full_h, full_g = self._with_slack(hessian, gradient)
        big = np.full(self._ns, 1e30)  # DAQP's infinity
        upper = np.concatenate([self._u_bound, big, accel_hi, big, arm_hi])
        lower = np.concatenate([-self._u_bound, np.zeros(self._ns), accel_lo, arm_lo, -big])
        return daqp.solve(full_h, full_g, self._a_soft, upper, lower, self._soft_sense.copy())


class MPCRobot(PlanFollowingRobot):
    """One robot: plan -> reference over the horizon -> MPC -> first command -> action."""

    def __init__(self, robot: RobotModel, dt: float, plan: PlanParameters, mpc: TrackingMPC) -> None:
        super().__init__(robot, plan, dt, rate_limit_from_applied=mpc.respect_joint_limits)
        self.mpc = mpc
        self.command = BaseFrameCommand(robot)
        self._ee = robot.frame_id(EE_FRAME)
        self._state_joints = np.array([robot.joint_index(name) for name in STATE_JOINTS])

    def act(self, obs: np.ndarray) -> np.ndarray:
        view = local_view(self.robot, obs)
        step = self.plan.step(view)
        p0 = view.ee.translation
        k = np.arange(1, self.mpc.horizon + 1)
        if step.feedforward:
            ref = p0[:, None] + np.outer(step.target - p0, k)
        else:
            ref = np.repeat(step.target[:, None], self.mpc.horizon, axis=1)
        self.robot.update(view.q)
        jac = self.robot.frame_jacobian(self._ee, LOCAL_WORLD_ALIGNED)[:3] @ self.command.selection(view.q)
        x0 = view.q[self._state_joints]
        u_prev = self.command_before(view)
        try:
            u = self.mpc.solve(x0, p0, jac, u_prev, ref)[:, 0]
        except RuntimeError:
            u = np.full(5, np.nan)
        if not np.all(np.isfinite(u)):
            self.failures += 1
            u = np.zeros(5)
        return command_to_action(np.clip(u, -self.mpc.u_max, self.mpc.u_max), step.grip, VELOCITY_SCALE)


class MPCController(PlanFollowingController):
    """MPC tracking for both robots of every environment (one QP structure, built once, shared by all);
    ``options`` are :class:`MPCOptions`."""

    name = "mpc"
    Options = MPCOptions

    def __init__(self, dt: float, plan: PlanParameters | None = None, **options) -> None:
        super().__init__(dt, plan)
        self.mpc = TrackingMPC(self.robot_model, dt, MPCOptions(**options))

    def make_robot_controller(self, agent: int) -> RobotController:
        return MPCRobot(self.robot_model, self.dt, self.plan, self.mpc)
