"""Safety-filter QP solve time per robot, per solver, against mink's solve_ik on the same task.

States come from a rollout: random piecewise-constant references (each held for a random
0.1 to 1 s, uniform over the actuator ranges) go through the filter, and the robot's
configuration integrates the filtered command (``q += S(q) u dt``), so every recorded
``(q, u_ref, u_prev)`` is one the filter meets in operation: joint limits, velocity limits
and acceleration limits are active in a good share of them. Every solver's filter and mink
are timed on the same states, block by block in a rotating order (the machine is shared).
Each timed call is one ``SafetyFilter.filter`` (validation, constraints, feasibility check of
the reference, and the QP solve where the reference is not feasible). ``batch_us_per_robot``
is the environment's call, ``filter_batch`` over ``--batch-size`` robots, divided by that
number (median over batches); compare it with ``mink_mean_us``, a per-call mean as well.

mink solves the same task on the same states: the MuJoCo model of the same MJCF, decision
variable the 8-D joint velocity with base yaw and fingers frozen (equality constraints), a
custom task with the filter's cost ``w_twist |J (v - v_ref)|^2 + w_joint |v - v_ref|^2``
(Jacobian from ``mj_jacSite``), mink's ``ConfigurationLimit`` (gain 0.95) and
``VelocityLimit`` (actuator ranges), and a custom acceleration limit written in the
filter's base-frame command, solver ``"daqp"``. The one difference is the position limit's
form (mink's ``gain * gap``; the filter's braking-aware bound): same rows, same cost.
"""

from __future__ import annotations

import argparse
import time
import warnings

import mink
import mujoco
import numpy as np

from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, SOLVERS
from hybrid_transport.kinematics.robot_model import BASE_JOINTS, FINGER_JOINTS, RobotModel
from hybrid_transport.kinematics.safety_filter import FilterStatus, SafetyFilter, SafetyFilterConfig

NAME = "ik"
REFERENCE_MINK_US = 87.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--iterations", type=int, default=2000, help="timed states per solver")
    parser.add_argument("--batch-size", type=int, default=64, help="robots per filter_batch call")
    parser.add_argument("--dt", type=float, default=0.05, help="control period (s)")
    parser.add_argument("--seed", type=int, default=0)


def _rollout_states(
    robot: RobotModel, sf: SafetyFilter, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` consistent ``(q, u_ref, u_prev)`` states from a random-reference rollout."""
    u_max = np.array([0.22, 0.22, 0.2, 1.2, 1.5])
    q = robot.random_configuration(rng, margin=0.01)
    u_prev = np.zeros(5)
    u_ref = rng.uniform(-u_max, u_max)
    hold = 0
    qs, refs, prevs = np.empty((n, robot.nq)), np.empty((n, 5)), np.empty((n, 5))
    for i in range(n):
        if hold == 0:
            u_ref = rng.uniform(-u_max, u_max)
            hold = int(rng.integers(2, 21))
        hold -= 1
        qs[i], refs[i], prevs[i] = q, u_ref, u_prev
        u = sf.filter(q, u_ref, u_prev).u
        q = q + sf.command.joint_velocity(q, u) * sf.dt
        u_prev = u
    return qs, refs, prevs


def _percentiles_us(seconds: np.ndarray) -> tuple[float, float]:
    values = np.asarray(seconds) * 1e6
    return float(np.median(values)), float(np.percentile(values, 99))


class _MinkReferenceTask(mink.Task):
    r"""The filter's cost as a mink task: residual ``W^{1/2} [J_site; I] (dq - v_ref dt)``."""

    def __init__(self, model: mujoco.MjModel, site: str, twist_weight: np.ndarray, joint_weight: float) -> None:
        nv = model.nv
        super().__init__(cost=np.concatenate([np.sqrt(twist_weight), np.full(nv, np.sqrt(joint_weight))]), gain=1.0)
        self.site_id = model.site(site).id
        self.model = model
        self.v_ref = np.zeros(nv)
        self.dt = 1.0
        self._jacobian = np.zeros((6 + nv, nv))
        self._jacobian[6:] = np.eye(nv)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        mujoco.mj_jacSite(self.model, configuration.data, self._jacobian[:3], self._jacobian[3:6], self.site_id)
        return self._jacobian

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return -self.compute_jacobian(configuration) @ (self.v_ref * self.dt)

    def compute_qp_residual(self, configuration: mink.Configuration) -> tuple[np.ndarray, np.ndarray, float]:
        jacobian = self.compute_jacobian(configuration)
        return self._weighted_residual(-jacobian @ (self.v_ref * self.dt), jacobian)


class _MinkAccelerationLimit(mink.Limit):
    r"""``|S^T dq / dt - u_prev| <= a dt``: the filter's acceleration limit in mink's variable."""

    def __init__(self, max_acceleration: np.ndarray) -> None:
        self.max_acceleration = max_acceleration
        self.S = np.zeros((8, 5))
        self.u_prev = np.zeros(5)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.limits.Constraint:
        St = self.S.T
        step = self.max_acceleration * dt * dt
        center = self.u_prev * dt
        return mink.limits.Constraint(G=np.vstack([St, -St]), h=np.concatenate([center + step, step - center]))


class _MinkProblem:
    """mink's solve_ik on the filter's task (see the module docstring), one state at a time."""

    def __init__(self, robot: RobotModel, sf: SafetyFilter) -> None:
        self.sf = sf
        model = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
        self.configuration = mink.Configuration(model)
        cfg = sf.config
        self.task = _MinkReferenceTask(model, cfg.frame, np.asarray(cfg.twist_weight), float(cfg.joint_weight))
        self.task.dt = sf.dt
        velocities = {
            name: float(robot.v_upper[robot.joint_index(name)])
            for name in robot.joint_names
            if np.isfinite(robot.v_upper[robot.joint_index(name)])
        }
        self.acceleration = _MinkAccelerationLimit(sf.max_acceleration)
        self.limits = [
            mink.ConfigurationLimit(model, gain=cfg.position_gain),
            mink.VelocityLimit(model, velocities),
            self.acceleration,
        ]
        frozen = [int(model.joint(name).dofadr[0]) for name in (BASE_JOINTS[2], *FINGER_JOINTS)]
        self.freeze = mink.DofFreezingTask(model, dof_indices=frozen)

    def prepare(self, q: np.ndarray, u_ref: np.ndarray, u_prev: np.ndarray) -> None:
        """Per-state data that the filter gets as its input (u_ref, u_prev) in mink's variable."""
        S = self.sf.command.selection(q)
        self.v_ref = S @ u_ref
        self.acceleration.S[:] = S
        self.acceleration.u_prev[:] = u_prev

    def solve(self, q: np.ndarray) -> bool:
        """One timed step: update the configuration, set the reference, solve. False if mink found no solution."""
        self.configuration.update(q)
        self.task.v_ref[:] = self.v_ref
        try:
            mink.solve_ik(
                self.configuration, [self.task], self.sf.dt, "daqp", limits=self.limits, constraints=[self.freeze]
            )
        except mink.exceptions.NoSolutionFound:
            return False
        return True


def run(args: argparse.Namespace) -> dict:
    rng = np.random.default_rng(args.seed)
    robot = RobotModel()
    default = SafetyFilter(robot, dt=args.dt)
    qs, refs, prevs = _rollout_states(robot, default, args.iterations, rng)
    n = len(qs)
    filters = {name: SafetyFilter(robot, dt=args.dt, config=SafetyFilterConfig(solver=name)) for name in SOLVERS}
    mink_problem = _MinkProblem(robot, default)
    # qpsolvers' OSQP path warns on every call that it converts dense matrices to sparse.
    warnings.filterwarnings("ignore", module="qpsolvers")

    # Timing in blocks of states: every block is timed for each solver's filter and for mink
    # (in a rotating order), so that load from other processes hits all of them alike while
    # each keeps its caches warm within a block.
    names = [*SOLVERS, "mink"]
    times = {name: np.empty(n) for name in names}
    outputs = {name: np.empty((n, 5)) for name in SOLVERS}
    statuses = {name: np.empty(n, dtype=int) for name in SOLVERS}
    intervened = np.empty(n, dtype=bool)
    mink_failures = 0
    clock = time.perf_counter
    for i in range(min(50, n)):  # warm-up
        for name in SOLVERS:
            filters[name].filter(qs[i], refs[i], prevs[i])
        mink_problem.prepare(qs[i], refs[i], prevs[i])
        mink_problem.solve(qs[i])
    block = 100
    for b, start in enumerate(range(0, n, block)):
        rows = range(start, min(start + block, n))
        for name in names[b % len(names) :] + names[: b % len(names)]:
            if name == "mink":
                for i in rows:
                    mink_problem.prepare(qs[i], refs[i], prevs[i])
                    t0 = clock()
                    solved = mink_problem.solve(qs[i])
                    times[name][i] = clock() - t0
                    mink_failures += not solved
                continue
            sf = filters[name]
            for i in rows:
                t0 = clock()
                result = sf.filter(qs[i], refs[i], prevs[i])
                times[name][i] = clock() - t0
                outputs[name][i] = result.u
                statuses[name][i] = result.status
                if name == DEFAULT_SOLVER:
                    intervened[i] = result.intervened

    median_us, p99_us = _percentiles_us(times[DEFAULT_SOLVER])
    mink_median_us, mink_p99_us = _percentiles_us(times["mink"])
    solved = {name: statuses[name] <= FilterStatus.ACCELERATION_RELAXED for name in SOLVERS}
    reference = outputs[DEFAULT_SOLVER]
    solver_max_abs_diff = {}
    for name in SOLVERS:
        both = solved[name] & solved[DEFAULT_SOLVER]
        solver_max_abs_diff[name] = float(np.max(np.abs(outputs[name][both] - reference[both]), initial=0.0))

    # The environment's call: filter_batch over M robots; per-robot time = batch time / M.
    M = args.batch_size
    per_robot = []
    for start in range(0, n - M + 1, M):
        rows = slice(start, start + M)
        t0 = clock()
        default.filter_batch(qs[rows], refs[rows], prevs[rows])
        per_robot.append((clock() - t0) / M)
    batch_us_per_robot = _percentiles_us(np.array(per_robot))[0] if per_robot else None
    mink_mean_us = float(np.mean(times["mink"]) * 1e6)

    qp_rows = intervened
    median_qp = _percentiles_us(times[DEFAULT_SOLVER][qp_rows])[0] if qp_rows.any() else None
    return {
        "solver": DEFAULT_SOLVER,
        "iterations": n,
        "dt": args.dt,
        "median_us": median_us,
        "p99_us": p99_us,
        "intervention_fraction": float(np.mean(intervened)),
        "median_us_interventions": median_qp,
        "median_us_passthrough": _percentiles_us(times[DEFAULT_SOLVER][~qp_rows])[0] if (~qp_rows).any() else None,
        "status_counts": {s.name: int(np.count_nonzero(statuses[DEFAULT_SOLVER] == s)) for s in FilterStatus},
        "mean_us": float(np.mean(times[DEFAULT_SOLVER]) * 1e6),
        "batch_size": M,
        "batch_us_per_robot": batch_us_per_robot,
        "batch_speedup_vs_mink_mean": mink_mean_us / batch_us_per_robot if batch_us_per_robot else None,
        "solver_median_us": {name: _percentiles_us(times[name])[0] for name in SOLVERS},
        "solver_median_us_interventions": {
            name: _percentiles_us(times[name][qp_rows])[0] if qp_rows.any() else None for name in SOLVERS
        },
        "solver_max_abs_diff_vs_default": solver_max_abs_diff,
        "mink_median_us": mink_median_us,
        "mink_p99_us": mink_p99_us,
        "mink_mean_us": mink_mean_us,
        "mink_failures": mink_failures,
        "speedup_vs_mink": mink_median_us / median_us,
        "speedup_vs_mink_interventions": mink_median_us / median_qp if median_qp else None,
        "reference_mink_us": REFERENCE_MINK_US,
    }
