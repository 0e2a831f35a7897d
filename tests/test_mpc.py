"""The MPC's condensed numpy QP against the same QP written out with ``casadi.Opti`` (the formulation it replaced).

The reference below is the tracking QP as ``controllers.mpc`` built it before the condensed form: states rolled out
symbolically, speed, acceleration and softened joint-limit rows, one slack per arm joint and step with an exact
(L1) plus quadratic penalty. The controller's plan must be that QP's solution, with the hard-first DAQP path, the
softened fallback and the CasADi conic path for the other solvers.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from controllers.mpc import STATE_JOINTS, MPCOptions, TrackingMPC
from controllers.transport_plan import WORKING_ARM_FLEX
from hybrid_transport.kinematics import BaseFrameCommand, RobotModel
from hybrid_transport.kinematics.robot_model import EE_FRAME, LOCAL_WORLD_ALIGNED


def reference_mpc(mpc: TrackingMPC, options: MPCOptions) -> ca.Function:
    """The QP with ``casadi.Opti('conic')`` and DAQP: (x0, p0, J, u_prev, ref) -> (plan, slack)."""
    horizon, dt = mpc.horizon, mpc.dt
    opti = ca.Opti("conic")
    u = opti.variable(5, horizon)
    slack = opti.variable(3, horizon)
    x0, p0, jac, u_prev = opti.parameter(5), opti.parameter(3), opti.parameter(3, 5), opti.parameter(5)
    ref = opti.parameter(3, horizon)
    cost, x, previous = 0, x0, u_prev
    for k in range(horizon):
        uk = u[:, k]
        x = x + uk * dt
        p = p0 + jac @ (x - x0)
        cost += options.position_weight * ca.sumsqr(p - ref[:, k])
        cost += options.orientation_weight * (x[3] + x[4] + math.pi) ** 2
        cost += options.posture_weight * (x[3] - WORKING_ARM_FLEX) ** 2
        cost += options.effort_weight * ca.sumsqr(uk) + options.smoothness_weight * ca.sumsqr(uk - previous)
        opti.subject_to(opti.bounded(-mpc.u_max, uk, mpc.u_max))
        opti.subject_to(opti.bounded(-mpc.a_max * dt, uk - previous, mpc.a_max * dt))
        opti.subject_to(opti.bounded(mpc.x_lo[2:] - slack[:, k], x[2:], mpc.x_hi[2:] + slack[:, k]))
        opti.subject_to(slack[:, k] >= 0)
        cost += options.slack_weight * (ca.sum1(slack[:, k]) + ca.sumsqr(slack[:, k]))
        previous = uk
    opti.minimize(cost)
    opti.solver("daqp", {"error_on_fail": False, "print_time": False})
    return opti.to_function("reference", [x0, p0, jac, u_prev, ref], [u, slack])


def random_problems(robot: RobotModel, horizon: int, count: int, seed: int, braking: bool):
    """Benchmark-like starts: random configuration, random previous command, a reference 0.1 m away; with
    ``braking`` the previous command drives an arm joint towards a limit it is already near (slack needed)."""
    command = BaseFrameCommand(robot)
    ee = robot.frame_id(EE_FRAME)
    joints = [robot.joint_index(n) for n in STATE_JOINTS]
    u_max = np.array([robot.v_upper[j] for j in joints])
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = robot.random_configuration(rng, margin=0.03)
        q[:3] = 0.0
        u_prev = rng.uniform(-1, 1, 5) * u_max * 0.5
        if braking:
            j = int(rng.integers(2, 5))
            side = rng.choice([-1.0, 1.0])
            limit = robot.q_upper[joints[j]] if side > 0 else robot.q_lower[joints[j]]
            q[joints[j]] = limit - side * 0.03
            u_prev[j] = side * u_max[j]
        robot.update(q)
        jac = robot.frame_jacobian(ee, LOCAL_WORLD_ALIGNED)[:3] @ command.selection(q)
        p0 = robot.frame_placement(ee).translation.copy()
        ref = np.repeat((p0 + rng.normal(0.0, 0.1, 3))[:, None], horizon, axis=1)
        yield q[joints], p0, jac, u_prev, ref


@pytest.mark.parametrize("braking", [False, True])
def test_condensed_daqp_plan_is_the_opti_plan(braking):
    robot = RobotModel()
    options = MPCOptions()
    mpc = TrackingMPC(robot, 0.05, options)
    reference = reference_mpc(mpc, options)
    used_slack = 0
    for args in random_problems(robot, mpc.horizon, 40, seed=3, braking=braking):
        plan = mpc.solve(*args)
        expected, slack = (np.asarray(v) for v in reference(*args))
        used_slack += bool(np.max(slack) > 1e-6)
        assert plan.shape == (5, mpc.horizon)
        np.testing.assert_allclose(plan, expected, atol=1e-5)
    # the braking starts exercise the softened QP (limits that cannot hold), the others mostly not
    if braking:
        assert used_slack >= 10
    else:
        assert used_slack <= 5


def test_condensed_plan_without_joint_limits_and_other_horizon():
    robot = RobotModel()
    options = MPCOptions(horizon=6, respect_joint_limits=False, posture_weight=0.3)
    mpc = TrackingMPC(robot, 0.05, options)
    reference = reference_mpc(mpc, options)
    for args in random_problems(robot, mpc.horizon, 15, seed=5, braking=True):
        np.testing.assert_allclose(mpc.solve(*args), np.asarray(reference(*args)[0]), atol=1e-5)


def test_other_solvers_through_casadi_give_the_daqp_plan():
    robot = RobotModel()
    daqp_mpc = TrackingMPC(robot, 0.05, MPCOptions())
    qpoases_mpc = TrackingMPC(robot, 0.05, MPCOptions(solver="qpoases"))
    for args in random_problems(robot, daqp_mpc.horizon, 10, seed=8, braking=False):
        np.testing.assert_allclose(qpoases_mpc.solve(*args), daqp_mpc.solve(*args), atol=1e-5)


def test_benchmark_reports_its_figures_beside_the_calibration():
    import argparse

    from hybrid_transport.benchmarks import mpc as bench

    result = bench.run(argparse.Namespace(solver="daqp", horizon=10, solves=20, all_solvers=False))
    assert result["calibration_qp_us"] > 0.0
    assert result["median_ms"] > 0.0 and result["p99_ms"] >= result["median_ms"]
    assert result["median_over_calibration"] == pytest.approx(result["median_ms"] * 1e3 / result["calibration_qp_us"])
    assert result["max_rate_bound_violation"] < 1e-6
    assert 0 <= result["softened_solves"] <= 20
