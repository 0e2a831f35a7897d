"""MPC solve time: the tracking QP of controllers.mpc at random states and references.

The figures are read beside ``calibration_qp_us``
(:func:`hybrid_transport.benchmarks.calibration.reference_qp_solve_us`: the median DAQP solve of a fixed 20 x 40
QP, measured in the same run before the timed solves); ``median_over_calibration`` is ``median_ms`` in units of
that solve, the figure to compare across runs on a machine whose speed varies.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hybrid_transport.cli.options import int_in

NAME = "mpc"
TARGET_MEDIAN_MS = 5.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--solver", default="daqp", help="QP solver (daqp; osqp, qpoases, proxqp via casadi.conic)")
    parser.add_argument("--horizon", type=int_in(1, 100, " steps"), default=10)
    parser.add_argument("--solves", type=int_in(1, 1_000_000), default=500)
    parser.add_argument("--all-solvers", action="store_true", help="also time osqp, qpoases and proxqp")


def _time_solver(solver: str, horizon: int, solves: int) -> dict:
    from controllers.mpc import STATE_JOINTS, MPCOptions, TrackingMPC
    from hybrid_transport.kinematics import BaseFrameCommand, RobotModel
    from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL_WORLD_ALIGNED

    robot = RobotModel()
    command = BaseFrameCommand(robot)
    mpc = TrackingMPC(robot, 0.05, MPCOptions(horizon=horizon, solver=solver))
    ee = robot.frame_id(EE_FRAME)
    joints = [robot.joint_index(n) for n in STATE_JOINTS]
    rng = np.random.default_rng(0)
    times, rate_violations, joint_overshoot = [], [], []
    for _ in range(solves):
        q = robot.random_configuration(rng, margin=0.03)
        q[:3] = 0.0
        robot.update(q)
        jac = robot.frame_jacobian(ee, LOCAL_WORLD_ALIGNED)[:3] @ command.selection(q)
        p0 = robot.frame_placement(ee).translation.copy()
        u_prev = rng.uniform(-1, 1, 5) * mpc.u_max * 0.5
        ref = np.repeat((p0 + rng.normal(0.0, 0.1, 3))[:, None], horizon, axis=1)
        start = time.perf_counter()
        plan = mpc.solve(q[joints], p0, jac, u_prev, ref)
        times.append(time.perf_counter() - start)
        # Bounds of the plan: velocity, acceleration (vs the previous command), joint limits.
        steps = np.column_stack([u_prev, plan])
        accel = np.abs(np.diff(steps, axis=1)) - mpc.a_max[:, None] * mpc.dt
        speed = np.abs(plan) - mpc.u_max[:, None]
        x = q[joints][:, None] + np.cumsum(plan, axis=1) * mpc.dt
        joint = np.maximum(mpc.x_lo[:, None] - x, x - mpc.x_hi[:, None])[2:]
        rate_violations.append(max(accel.max(), speed.max()))
        joint_overshoot.append(joint.max())
    ms = np.array(times) * 1e3
    return {
        "median_ms": float(np.median(ms)),
        "p99_ms": float(np.percentile(ms, 99)),
        # solves whose hard-limit QP was infeasible or bound by a limit harder than the exact penalty (DAQP only)
        "softened_solves": mpc.softened_solves,
        # hard bounds: velocity and acceleration (should be ~0, solver tolerance)
        "max_rate_bound_violation": float(max(0.0, max(rate_violations))),
        # soft bound: joint limits (with margin) may be overshot when a random start cannot brake in time
        "max_joint_margin_overshoot": float(max(0.0, max(joint_overshoot))),
    }


def run(args: argparse.Namespace) -> dict:
    from hybrid_transport.benchmarks.calibration import reference_qp_solve_us

    calibration_us = reference_qp_solve_us()
    main = _time_solver(args.solver, args.horizon, args.solves)
    result = {"benchmark": NAME, "solver": args.solver, "horizon": args.horizon, "solves": args.solves, **main,
              "calibration_qp_us": calibration_us,
              "median_over_calibration": main["median_ms"] * 1e3 / calibration_us,
              "target_median_ms": TARGET_MEDIAN_MS}
    if args.all_solvers:
        for other in ("osqp", "qpoases", "proxqp"):
            if other != args.solver:
                result[f"{other}_median_ms"] = _time_solver(other, args.horizon, max(50, args.solves // 5))["median_ms"]
    return result
