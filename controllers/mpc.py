r"""Model-predictive controller: the grasp-and-carry plan tracked by a CasADi QP over a horizon.

Every control step, each robot solves, over ``horizon`` periods of length :math:`\Delta t`,

.. math::

    \min_{u_0..u_{N-1}} \sum_{k=1}^{N} w_p \| p_0 + J\,(x_k - x_0) - r_k \|^2
        + w_o\,(\phi_k + \pi)^2 + \sum_{k=0}^{N-1} w_u \|u_k\|^2 + w_{\Delta} \|u_k - u_{k-1}\|^2

    \text{s.t.}\quad x_{k+1} = x_k + u_k \Delta t,\quad |u_k| \le \bar u,\quad
    |u_k - u_{k-1}| \le \bar a \Delta t,\quad x_{min} + m \le x_k \le x_{max} - m \ \text{(arm joints)}

with :math:`x = (x_b, y_b, q_{lift}, q_{flex}, q_{wrist})` (base position in the robot's current
base frame, so :math:`x_0` has zero base entries), :math:`u` the 5-D command, :math:`p_0` and
:math:`J = J_p S` the end-effector position and its command-space Jacobian from Pinocchio at the
current configuration (the kinematics are linearized each step; no second kinematic model),
:math:`\phi = q_{flex} + q_{wrist}` the hand's pitch (:math:`-\pi`: pointing down; exact, since both
joints turn about the same axis), :math:`u_{-1}` the previous command and :math:`r_k` the plan's
end-effector reference: the target itself for approach, descend and hold, and the target moving on
at the carry velocity (``r_k = p_0 + k\,\delta``) during carry. The QP is built once with
``casadi.Opti('conic')`` and turned into a function of its parameters; each step solves it and
applies :math:`u_0`. The default conic solver is DAQP (exact active set): ``hybrid-transport bench
mpc`` measured 0.49 ms median per solve against 4.1 ms for proxqp, 4.6 ms for qpOASES and 5.2 ms
for OSQP on this problem (N = 10, 50 variables, 130 constraints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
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
    #: CasADi conic solver
    solver: str = field(default="daqp", metadata=one_of("daqp", "osqp", "qpoases", "proxqp"))


#: the default options (frozen, so one shared instance is safe)
DEFAULT_MPC_OPTIONS = MPCOptions()


class TrackingMPC:
    """The horizon QP above as a CasADi function of (x0, p0, J, u_prev, references)."""

    def __init__(self, robot: RobotModel, dt: float, options: MPCOptions = DEFAULT_MPC_OPTIONS) -> None:
        horizon = options.horizon
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = horizon
        self.dt = dt
        self.respect_joint_limits = bool(options.respect_joint_limits)
        joints = [robot.joint_index(name) for name in STATE_JOINTS]
        self.u_max = np.array([robot.v_upper[j] for j in joints])
        self.a_max = np.asarray(options.max_acceleration, dtype=float)
        x_lo = np.array([-np.inf, -np.inf] + [robot.q_lower[j] + options.joint_margin for j in joints[2:]])
        x_hi = np.array([np.inf, np.inf] + [robot.q_upper[j] - options.joint_margin for j in joints[2:]])
        if not options.respect_joint_limits:  # rely on the safety filter for them, as a learned policy does
            x_lo[2:], x_hi[2:] = -1e3, 1e3
        self.x_lo, self.x_hi = x_lo, x_hi

        opti = ca.Opti("conic")
        u = opti.variable(5, horizon)
        slack = opti.variable(3, horizon)  # joint-limit softening: keeps every start feasible
        x0 = opti.parameter(5)
        p0 = opti.parameter(3)
        jac = opti.parameter(3, 5)
        u_prev = opti.parameter(5)
        ref = opti.parameter(3, horizon)
        cost = 0
        x = x0
        previous = u_prev
        for k in range(horizon):
            uk = u[:, k]
            x = x + uk * dt
            p = p0 + jac @ (x - x0)
            cost += options.position_weight * ca.sumsqr(p - ref[:, k])
            cost += options.orientation_weight * (x[3] + x[4] + math.pi) ** 2
            cost += options.posture_weight * (x[3] - WORKING_ARM_FLEX) ** 2
            cost += options.effort_weight * ca.sumsqr(uk) + options.smoothness_weight * ca.sumsqr(uk - previous)
            opti.subject_to(opti.bounded(-self.u_max, uk, self.u_max))
            opti.subject_to(opti.bounded(-self.a_max * dt, uk - previous, self.a_max * dt))
            opti.subject_to(opti.bounded(x_lo[2:] - slack[:, k], x[2:], x_hi[2:] + slack[:, k]))
            opti.subject_to(slack[:, k] >= 0)
            # An exact (L1) penalty plus a quadratic one: no slack is used unless the limits cannot hold.
            cost += options.slack_weight * (ca.sum1(slack[:, k]) + ca.sumsqr(slack[:, k]))
            previous = uk
        opti.minimize(cost)
        plugin_options: dict = {"error_on_fail": False, "print_time": False}
        if options.solver == "osqp":
            plugin_options["osqp"] = {
                "verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 4000, "polishing": False
            }
        elif options.solver == "qpoases":
            plugin_options["printLevel"] = "none"
        opti.solver(options.solver, plugin_options)
        self._solve = opti.to_function("mpc", [x0, p0, jac, u_prev, ref], [u])
        self.last_plan: np.ndarray | None = None

    def solve(self, x0: np.ndarray, p0: np.ndarray, jac: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The planned commands (5, horizon), column k is u_k.

        Raises RuntimeError when the solver fails (e.g. an infeasible start inside the joint margin).
        """
        plan = np.asarray(self._solve(x0, p0, jac, u_prev, ref))
        self.last_plan = plan
        return plan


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
    """CasADi MPC tracking for both robots of every environment (one compiled QP shared by all);
    ``options`` are :class:`MPCOptions`."""

    name = "mpc"
    Options = MPCOptions

    def __init__(self, dt: float, plan: PlanParameters | None = None, **options) -> None:
        super().__init__(dt, plan)
        self.mpc = TrackingMPC(self.robot_model, dt, MPCOptions(**options))

    def make_robot_controller(self, agent: int) -> RobotController:
        return MPCRobot(self.robot_model, self.dt, self.plan, self.mpc)
