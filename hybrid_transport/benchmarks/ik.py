"""Safety-filter time per robot in the environment's configuration, against mink's solve_ik on the same states.

Configuration: the safety filter exactly as ``scenarios/train.toml`` builds it (table half-space
on for the 12 guard corners of the pads and palm, the scenario's position margin and clearance).
States: recorded from environment episodes of that scenario (``--num-envs`` environments, smooth
random actions, each robot's ``(q, u_ref, u_prev, table offset)`` as the environment handed it
to the filter, with the arm servos' position targets), so joint, velocity, acceleration and
table limits are active as often as they are in operation.

Figures: ``median_us`` / ``p99_us`` are one robot's ``SafetyFilter.filter`` call (validation,
assembly, pass-through test, QP where needed); ``batch_per_robot_us`` is the environment's
call, ``filter_batch`` over ``--batch-size`` robots (the whole batch in one evaluation), divided
by that number (median over batches). ``speedup_vs_mink`` and ``speedup_batched_vs_mink`` divide
mink's median by those. ``solver_median_us`` times the single-robot call per solver of the
general QP (which only the rows that the batched path does not settle reach). These are the
scenario's backend (``config.backend``, the compiled kernels by default);
``batch_per_robot_us_numpy`` is the batched call by the numpy reference backend on the same
states. ``single_over_batched`` is ``median_us / batch_per_robot_us``. ``calibration_qp_us`` is
:func:`~hybrid_transport.benchmarks.calibration.reference_qp_solve_us` measured in the same run
(this machine's speed now: read the figures as ratios to it).

mink solves the same task on the same states: the MuJoCo model of the same MJCF, decision
variable the 8-D joint velocity with base yaw and fingers frozen (equality constraints), a
custom task with the filter's cost ``w_twist |J (v - v_ref)|^2 + w_joint |v - v_ref|^2``
(Jacobian from ``mj_jacSite``), mink's ``ConfigurationLimit`` (gain 0.95) and
``VelocityLimit`` (actuator ranges), a custom acceleration limit written in the filter's
base-frame command and a custom half-space limit with one row per guard corner (``mj_jac`` at
the corner), solver ``"daqp"``. What mink cannot express the same way: the braking forms of the
position and table rows (mink's rows are ``gain * gap``), the base's planar speed polygon (mink
bounds the world-axis slides) and the fallback ladder.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import warnings

import mujoco
import numpy as np

from hybrid_transport.benchmarks.calibration import reference_qp_solve_us
from hybrid_transport.cli.options import add_num_envs_option, int_in
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.extras import require
from hybrid_transport.kinematics.qp import DEFAULT_SOLVER, SOLVERS
from hybrid_transport.kinematics.robot_model import BASE_JOINTS, FINGER_JOINTS, RobotModel
from hybrid_transport.kinematics.safety_filter import FilterStatus, SafetyFilter
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv

mink = require("mink", "bench", "bench ik")

NAME = "ik"
REFERENCE_MINK_US = 87.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    add_num_envs_option(parser, "environments recorded (2 robots each)", default=16)
    parser.add_argument("--steps", type=int_in(1, 100_000), default=125, help="control steps recorded per environment")
    parser.add_argument("--batch-size", type=int_in(1, 100_000), default=64, help="robots per filter_batch call")
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0)


def _environment_states(scenario, envs: int, steps: int, seed: int) -> tuple[np.ndarray, ...]:
    """``(q, u_ref, u_prev, offset, arm position targets)`` of every robot-step of ``envs`` environments x ``steps``."""
    env = TransportEnv(scenario, num_envs=envs)
    original = env.safety.filter_batch
    recorded: list[tuple[np.ndarray, ...]] = []

    def record(q, u_ref, u_prev=None, **kwargs):
        recorded.append(
            (q.copy(), u_ref.copy(), u_prev.copy(), kwargs["half_space_offsets"].copy(),
             kwargs["position_targets"].copy())
        )
        return original(q, u_ref, u_prev, **kwargs)

    env.safety.filter_batch = record
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    action = np.zeros((envs, 2, 6))
    for _ in range(steps):
        action = 0.9 * action + 0.1 * rng.uniform(-1, 1, action.shape)  # smooth random exploration
        env.step(action)
    env.close()
    return tuple(np.concatenate([r[k] for r in recorded]) for k in range(5))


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


class _MinkHalfSpaceLimit(mink.Limit):
    r"""``n . (p_i + J_i dq) >= o`` as mink's ``gain * gap`` row, one per guard corner of the filter."""

    def __init__(self, model: mujoco.MjModel, sf: SafetyFilter) -> None:
        self.model = model
        self.points = [(model.body(p.frame).id, np.asarray(p.offset)) for p in sf.guard_points]
        self.gain = sf.half_space.gain
        self.offset = 0.0
        self._jacp = np.zeros((3, model.nv))

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float) -> mink.limits.Constraint:
        data = configuration.data
        G = np.zeros((len(self.points), self.model.nv))
        h = np.zeros(len(self.points))
        for i, (body, offset) in enumerate(self.points):
            p = data.xpos[body] + data.xmat[body].reshape(3, 3) @ offset
            mujoco.mj_jac(self.model, data, self._jacp, None, p, body)
            G[i] = -self._jacp[2]
            h[i] = self.gain * (p[2] - self.offset)
        return mink.limits.Constraint(G=G, h=h)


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
        self.half_space = _MinkHalfSpaceLimit(model, sf)
        self.limits = [
            mink.ConfigurationLimit(model, gain=cfg.position_gain),
            mink.VelocityLimit(model, velocities),
            self.acceleration,
            self.half_space,
        ]
        frozen = [int(model.joint(name).dofadr[0]) for name in (BASE_JOINTS[2], *FINGER_JOINTS)]
        self.q_lower = np.full(robot.nq, -np.inf)
        self.q_upper = np.full(robot.nq, np.inf)
        for name in FINGER_JOINTS:
            j = robot.joint_index(name)
            self.q_lower[j], self.q_upper[j] = robot.q_lower[j], robot.q_upper[j]
        self.freeze = mink.DofFreezingTask(model, dof_indices=frozen)

    def prepare(self, q: np.ndarray, u_ref: np.ndarray, u_prev: np.ndarray, offset: float) -> None:
        """Per-state data that the filter gets as its input (u_ref, u_prev, table) in mink's variable."""
        self.half_space.offset = offset
        S = self.sf.command.selection(q)
        self.v_ref = S @ u_ref
        self.acceleration.S[:] = S
        self.acceleration.u_prev[:] = u_prev

    def solve(self, q: np.ndarray) -> bool:
        """One timed step: update the configuration, set the reference, solve. False if mink found no solution.

        The fingers are outside the filter's QP; the gripper's torque can push them a little past
        their range, where mink's ConfigurationLimit would ask frozen joints to move (infeasible),
        so mink sees them clipped into their range."""
        q = np.clip(q, self.q_lower, self.q_upper)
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
    scenario = load_scenario(args.scenario)
    robot = RobotModel()
    config = scenario.safety_filter_config()
    dt = scenario.sim.control_period
    qs, refs, prevs, offsets, targets = _environment_states(scenario, args.num_envs, args.steps, args.seed)
    n = len(qs)
    default = SafetyFilter(robot, dt=dt, config=config)
    filters = {name: SafetyFilter(robot, dt=dt, config=dataclasses.replace(config, solver=name)) for name in SOLVERS}
    mink_problem = _MinkProblem(robot, default)
    # qpsolvers' OSQP path warns on every call that it converts dense matrices to sparse.
    warnings.filterwarnings("ignore", module="qpsolvers")

    # Timing in blocks of states: every block is timed for each solver's filter and for mink
    # (in a rotating order), so that load from other processes hits all of them alike while
    # each keeps its caches warm within a block.
    names = [*SOLVERS, "mink"]
    times = {name: np.empty(n) for name in names}
    statuses = np.empty(n, dtype=int)
    intervened = np.empty(n, dtype=bool)
    mink_failures = 0
    clock = time.perf_counter
    for i in range(min(50, n)):  # warm-up
        for name in SOLVERS:
            filters[name].filter(qs[i], refs[i], prevs[i], half_space_offset=offsets[i], position_targets=targets[i])
        mink_problem.prepare(qs[i], refs[i], prevs[i], offsets[i])
        mink_problem.solve(qs[i])
    block = 100
    for b, start in enumerate(range(0, n, block)):
        rows = range(start, min(start + block, n))
        for name in names[b % len(names) :] + names[: b % len(names)]:
            if name == "mink":
                for i in rows:
                    mink_problem.prepare(qs[i], refs[i], prevs[i], offsets[i])
                    t0 = clock()
                    solved = mink_problem.solve(qs[i])
                    times[name][i] = clock() - t0
                    mink_failures += not solved
                continue
            sf = filters[name]
            for i in rows:
                t0 = clock()
                result = sf.filter(qs[i], refs[i], prevs[i], half_space_offset=offsets[i], position_targets=targets[i])
                times[name][i] = clock() - t0
                if name == DEFAULT_SOLVER:
                    statuses[i] = result.status
                    intervened[i] = result.intervened

    median_us, p99_us = _percentiles_us(times[DEFAULT_SOLVER])
    mink_median_us, mink_p99_us = _percentiles_us(times["mink"])

    # The environment's call: filter_batch over M robots; per-robot time = batch time / M.
    M = args.batch_size
    numpy_filter = SafetyFilter(robot, dt=dt, config=dataclasses.replace(config, backend="numpy"))
    per_robot: dict[str, list[float]] = {"default": [], "numpy": []}
    for _ in range(3):
        for start in range(0, n - M + 1, M):
            rows = slice(start, start + M)
            for name, sf in (("default", default), ("numpy", numpy_filter)):
                t0 = clock()
                sf.filter_batch(
                    qs[rows], refs[rows], prevs[rows], half_space_offsets=offsets[rows], position_targets=targets[rows]
                )
                per_robot[name].append((clock() - t0) / M)
    batch_per_robot_us, batch_per_robot_us_numpy = (
        _percentiles_us(np.array(per_robot[name]))[0] if per_robot[name] else None for name in ("default", "numpy")
    )
    calibration_qp_us = reference_qp_solve_us()
    return {
        "config": {
            "scenario": scenario.name,
            "half_space": default.half_space is not None,
            "guard_points": len(default.guard_points),
            "table_clearance": scenario.safety_filter.table_clearance,
            "position_margin": config.position_margin,
            "solver": config.solver,
            "backend": config.backend,
            "dt": dt,
        },
        "states": n,
        "median_us": median_us,
        "p99_us": p99_us,
        "intervention_fraction": float(np.mean(intervened)),
        "status_counts": {s.name: int(np.count_nonzero(statuses == s)) for s in FilterStatus},
        "batch_size": M,
        "batch_per_robot_us": batch_per_robot_us,
        "batch_per_robot_us_numpy": batch_per_robot_us_numpy,
        "single_over_batched": median_us / batch_per_robot_us if batch_per_robot_us else None,
        "solver_median_us": {name: _percentiles_us(times[name])[0] for name in SOLVERS},
        "mink_median_us": mink_median_us,
        "mink_p99_us": mink_p99_us,
        "mink_failures": mink_failures,
        "speedup_vs_mink": mink_median_us / median_us,
        "speedup_batched_vs_mink": mink_median_us / batch_per_robot_us if batch_per_robot_us else None,
        "reference_mink_us": REFERENCE_MINK_US,
        "calibration_qp_us": calibration_qp_us,
    }
