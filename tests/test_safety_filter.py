"""The safety filter: exact pass-through, viability under the acceleration limit, the fallback
ladder, the batched filter held to the reference QP, and the guarded hand against the catalog."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
from reference_qp import reference_solve

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.kinematics.batch_kinematics import BatchKinematics
from hybrid_transport.kinematics.qp import QPStatus
from hybrid_transport.kinematics.robot_model import EE_FRAME, RobotModel
from hybrid_transport.kinematics.safety_filter import (
    TOLERANCE,
    FilterStatus,
    HalfSpaceConfig,
    KeepOutConfig,
    SafetyFilter,
    SafetyFilterConfig,
)
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.sim.scene import HOME_QPOS
from hybrid_transport.task.env import TransportEnv

DT = 0.05
U_MAX = np.array([0.22, 0.22, 0.2, 1.2, 1.5])
ARM = slice(3, 6)
TABLE = 0.35


@pytest.fixture(scope="module")
def sf(robot: RobotModel) -> SafetyFilter:
    return SafetyFilter(
        robot, dt=DT, config=SafetyFilterConfig(half_space=HalfSpaceConfig(offset=TABLE), position_margin=0.02)
    )


def _guard_heights(sf: SafetyFilter, q: np.ndarray) -> np.ndarray:
    """(M, P) heights of the guard points at configurations (M, 8)."""
    kin = BatchKinematics(sf.robot, sf.guard_points)
    positions, _, _ = kin.compute(q, [0])
    return positions[..., 2]


def _mid_configuration(yaw: float = 0.3) -> np.ndarray:
    return np.array([0.1, -0.2, yaw, 0.35, -1.3, -0.3, 0.02, 0.02])


def test_reference_passes_through_exactly_when_no_limit_is_active(sf: SafetyFilter) -> None:
    rng = np.random.default_rng(0)
    q = _mid_configuration()
    for _ in range(50):
        u_prev = rng.uniform(-0.5, 0.5, size=5) * U_MAX
        u_ref = u_prev + rng.uniform(-1.0, 1.0, size=5) * sf.max_acceleration * DT * 0.9
        result = sf.filter(q, u_ref, u_prev, half_space_offset=0.0)  # table far below the hand
        assert result.status is FilterStatus.OK and not result.intervened
        np.testing.assert_array_equal(result.u, u_ref)
        # The reference QP (not only the pass-through test) returns the reference as well.
        solved = reference_solve(sf, q, u_ref, u_prev, 0.0)
        assert solved.status is QPStatus.SOLVED
        np.testing.assert_allclose(solved.u, u_ref, atol=1e-9)


def _adversarial_references(rng: np.random.Generator, steps: int, robots: int) -> np.ndarray:
    """Piecewise-constant references, held 0.1 to 1.5 s, up to 1.3x the actuator ranges, the lift
    biased downwards: they drive the hand into the table and the joints into their limits."""
    refs = np.empty((steps, robots, 5))
    for m in range(robots):
        i = 0
        while i < steps:
            hold = int(rng.integers(2, 31))
            refs[i : i + hold, m] = rng.uniform(-1.3, 1.3, size=5) * U_MAX - [0.0, 0.0, 0.1, 0.0, 0.0]
            i += hold
    return refs


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_property_viable_under_the_acceleration_limit(robot: RobotModel, sf: SafetyFilter, backend: str) -> None:
    """16 robots x 640 steps (10,240 robot-steps) of adversarial references, each state integrated
    from the filtered command: the QP is never infeasible, no limit is crossed, and the
    acceleration limit holds at every step; for either backend, and the compiled one gives the numpy
    path's statuses and commands (to 1e-9) at every step."""
    reference = SafetyFilter(robot, dt=DT, config=dataclasses.replace(sf.config, backend="numpy"))
    sf = SafetyFilter(robot, dt=DT, config=dataclasses.replace(sf.config, backend=backend))
    rng = np.random.default_rng(7)
    robots, steps = 16, 640
    starts = []
    while len(starts) < robots:  # start anywhere with the hand above the clearance plane
        q = robot.random_configuration(rng, margin=0.03)
        q[6:] = 0.03
        if _guard_heights(sf, q[None]).min() > TABLE + 0.01:
            starts.append(q)
    q = np.array(starts)
    refs = _adversarial_references(rng, steps, robots)
    u_prev = np.zeros((robots, 5))
    offsets = np.full(robots, TABLE)
    statuses, heights, speeds, steps_taken, arm = [], [], [], [], []
    for k in range(steps):
        result = sf.filter_batch(q, refs[k], u_prev, half_space_offsets=offsets)
        if backend != "numpy":
            expected = reference.filter_batch(q, refs[k], u_prev, half_space_offsets=offsets)
            np.testing.assert_array_equal(result.status, expected.status)
            np.testing.assert_allclose(result.u, expected.u, rtol=0.0, atol=1e-9)
        statuses.append(result.status)
        steps_taken.append(np.abs(result.u - u_prev))
        speeds.append(np.hypot(result.u[:, 0], result.u[:, 1]))
        qdot = np.stack([sf.command.joint_velocity(qi, ui) for qi, ui in zip(q, result.u)])
        q = q + qdot * DT
        u_prev = result.u
        heights.append(_guard_heights(sf, q).min(axis=1))
        arm.append(q[:, ARM].copy())
    statuses, arm = np.array(statuses), np.array(arm)
    assert np.all(statuses == FilterStatus.OK), {
        FilterStatus(s).name: int(n) for s, n in zip(*np.unique(statuses, return_counts=True))
    }
    assert np.all(np.array(steps_taken) <= sf.max_acceleration * DT + 1e-12)
    assert np.all(np.array(speeds) <= sf.base_speed + 1e-12)
    assert np.all(arm >= robot.q_lower[ARM] - 1e-9) and np.all(arm <= robot.q_upper[ARM] + 1e-9)
    # The table rows are linearised over a step: the points stay above the plane up to that error.
    assert min(np.min(h) for h in heights) >= TABLE - 1e-3
    assert np.mean(np.array(heights) < TABLE + 0.01) > 0.05  # the references did press the hand down


def test_the_planar_speed_limit_keeps_the_direction(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, dt=DT)
    q = _mid_configuration(yaw=1.0)
    u_ref = np.array([0.22, 0.22, 0.0, 0.0, 0.0])
    u_prev = np.array([0.15, 0.15, 0.0, 0.0, 0.0])
    result = sf.filter(q, u_ref, u_prev)
    assert result.intervened and result.status is FilterStatus.OK
    np.testing.assert_allclose(result.u[:2], np.array([1.0, 1.0]) * 0.22 / math.sqrt(2.0), atol=1e-12)
    # whatever the yaw: the limit is in the base frame
    np.testing.assert_allclose(sf.filter(_mid_configuration(yaw=-2.0), u_ref, u_prev).u, result.u, atol=1e-12)


def test_a_point_pushed_below_the_table_softens_the_row_and_keeps_the_other_limits(
    robot: RobotModel, sf: SafetyFilter
) -> None:
    q = _mid_configuration()
    below = _guard_heights(sf, q[None]).min() + 0.02  # the plane 2 cm above the lowest point
    u_prev = np.array([0.05, 0.0, -0.1, 0.2, 0.0])
    result = sf.filter(q, np.zeros(5), u_prev, half_space_offset=below)
    assert result.status is FilterStatus.SOFTENED and result.intervened
    assert np.all(np.abs(result.u - u_prev) <= sf.max_acceleration * DT + 1e-12)  # acceleration kept
    assert result.u[2] > u_prev[2]  # and the lift pulls up as fast as that allows
    assert reference_solve(sf, q, np.zeros(5), u_prev, below).status is QPStatus.INFEASIBLE


def test_after_a_tracking_error_the_acceleration_gives_way_to_the_position_limit(
    robot: RobotModel, sf: SafetyFilter
) -> None:
    q = _mid_configuration()
    q[4] = robot.q_upper[4] - 0.005  # arm_flex inside the 0.02 margin, still moving up fast
    u_prev = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    result = sf.filter(q, u_prev, u_prev, half_space_offset=TABLE)
    assert result.status is FilterStatus.ACCELERATION_RELAXED
    # the least acceleration the position limit allows: the joint returns towards the margin, no faster
    assert result.u[3] <= 0.0 and result.u[3] >= -0.95 * 0.015 / DT - 1e-12
    others = [0, 1, 2, 4]
    assert np.all(np.abs(result.u[others] - u_prev[others]) <= sf.max_acceleration[others] * DT + 1e-12)


def test_batched_filter_equals_the_reference_qp_on_environment_states() -> None:
    """>= 1,000 (q, u_ref, u_prev, table) states recorded from environment episodes (random smooth
    actions and the scripted controller): the batched filter and the per-robot reference QP
    (Pinocchio, DAQP) agree to 1e-9 wherever the filter's status is OK."""
    from controllers.scripted import ScriptedController

    scenario = load_scenario(scenarios_dir() / "train.toml")
    recorded: list[tuple[np.ndarray, ...]] = []

    def record(original, q, u_ref, u_prev=None, **kwargs):
        result = original(q, u_ref, u_prev, **kwargs)
        recorded.append(
            (q.copy(), u_ref.copy(), u_prev.copy(), kwargs["half_space_offsets"].copy(),
             kwargs["position_targets"].copy(), result.u, result.status)
        )
        return result

    for driver in ("random", "scripted"):
        env = TransportEnv(scenario, num_envs=8)
        safety = env.safety
        safety.filter_batch = functools.partial(record, safety.filter_batch)
        out = env.reset(seed=3)
        rng = np.random.default_rng(3)
        action = np.zeros((8, 2, 6))
        controller = ScriptedController(env.control_period)
        controller.reset(8)
        for _ in range(40):
            if driver == "random":
                action = 0.8 * action + 0.2 * rng.uniform(-1, 1, action.shape)
            else:
                controller.set_previous_command(out.info.get("previous_command", np.zeros((8, 2, 5))))
                action = controller.act(out.obs)
            out = env.step(action)
        env.close()
    compared = intervened = 0
    worst = 0.0
    for q, u_ref, u_prev, offsets, targets, u, status in recorded:
        for i in np.flatnonzero(status == FilterStatus.OK):
            reference = reference_solve(safety, q[i], u_ref[i], u_prev[i], offsets[i], position_targets=targets[i])
            assert reference.status is QPStatus.SOLVED
            worst = max(worst, float(np.max(np.abs(reference.u - u[i]))))
            compared += 1
            intervened += bool(np.max(np.abs(u[i] - u_ref[i])) > TOLERANCE)
    assert compared >= 1000
    assert intervened >= 100  # the QP was active in a good share of them, not only pass-through
    assert worst <= 1e-9


def test_keep_out_point_is_in_the_robot_frame_and_each_robot_closes_only_its_share(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, dt=DT, config=SafetyFilterConfig(keep_out=KeepOutConfig(distance=0.6)))
    q = _mid_configuration(yaw=0.0)
    q[:2] = 0.0
    partner = np.array([0.7, 0.0, 0.0])  # 0.1 m of gap along the base's x axis
    toward = np.array([0.22, 0.0, 0.0, 0.0, 0.0])
    result = sf.filter(q, toward, toward, keep_out_point=partner)
    # braking speed of half the gap: the robot may not close more than its share
    assert result.intervened and 0.0 < result.u[0] < 0.22
    gap_used = result.u[0] * DT
    assert gap_used < 0.05
    # the same point behind the robot does not limit it
    assert not sf.filter(q, toward, toward, keep_out_point=-partner).intervened


def test_grasp_heights_of_every_catalog_object_clear_the_table_constraint(robot: RobotModel) -> None:
    """With the hand pointing down and the end-effector at a catalog grasp point, the pads' and the
    palm's lowest corners sit above the table top by more than the scenario's clearance plus 1 mm,
    so a grasp never rides on the constraint."""
    scenario = load_scenario(scenarios_dir() / "train.toml")
    sf = SafetyFilter(robot, dt=DT, config=scenario.safety_filter_config())
    q = HOME_QPOS.copy()
    robot.update(q)
    ee_z = robot.frame_position(robot.frame_id(EE_FRAME))[2]
    depth = ee_z - _guard_heights(sf, q[None]).min()  # lowest guard corner below the end-effector
    assert depth == pytest.approx(0.025, abs=1e-9)  # the pads' lower edge (pads 5 cm tall, centred)
    clearance = scenario.safety_filter.table_clearance
    for name, spec in scenario.catalog.items():
        above_table = float(np.min(spec.grasp_points[:, 2])) - spec.lowest_point()
        assert above_table - depth >= clearance + 1e-3 - 1e-9, name


def test_batch_isolates_bad_rows_and_brakes_them(robot: RobotModel, sf: SafetyFilter) -> None:
    q = np.tile(_mid_configuration(), (4, 1))
    u_prev = np.tile([0.1, -0.1, 0.1, 0.5, -0.5], (4, 1))
    u_ref = u_prev.copy()
    u_ref[1, 2] = np.nan
    q[2, 4] = np.inf
    batch = sf.filter_batch(q, u_ref, u_prev, half_space_offsets=np.full(4, TABLE))
    assert list(batch.status) == [
        FilterStatus.OK, FilterStatus.INVALID_REFERENCE, FilterStatus.INVALID_STATE, FilterStatus.OK
    ]
    np.testing.assert_array_equal(batch.u[0], u_ref[0])
    for i in (1, 2):  # braking: towards zero within the acceleration limit, the base radially
        assert np.all(np.abs(batch.u[i] - u_prev[i]) <= sf.max_acceleration * DT + 1e-12)
        assert np.all(np.abs(batch.u[i]) <= np.abs(u_prev[i]))
        a, b = batch.u[i, :2], u_prev[i, :2]
        assert a[0] * b[1] - a[1] * b[0] == pytest.approx(0.0, abs=1e-15)
    single = [sf.filter(q[i], u_ref[i], u_prev[i], half_space_offset=TABLE) for i in (0, 3)]
    np.testing.assert_array_equal(np.array([r.u for r in single]), batch.u[[0, 3]])


def test_a_wild_but_finite_state_gets_a_status_not_an_exception(robot: RobotModel, sf: SafetyFilter) -> None:
    q = np.tile(_mid_configuration(), (2, 1))
    q[1, 4] = 1e300
    batch = sf.filter_batch(q, np.tile(U_MAX, (2, 1)), np.zeros((2, 5)), half_space_offsets=np.full(2, TABLE))
    assert batch.status[1] != FilterStatus.OK
    assert np.all(np.isfinite(batch.u))


def test_bad_input_raises_at_the_single_call_boundary(sf: SafetyFilter) -> None:
    q = _mid_configuration()
    with pytest.raises(ValueError, match="q must have shape"):
        sf.filter(q[:5], np.zeros(5))
    with pytest.raises(ValueError, match="u_ref must be finite"):
        sf.filter(q, np.array([np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="u_prev must have shape"):
        sf.filter(q, np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError, match="u_ref must have shape"):
        sf.filter_batch(np.tile(q, (3, 1)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="max_acceleration"):
        SafetyFilterConfig(max_acceleration=(1.0, 1.0))
    with pytest.raises(ValueError, match="speed polygon"):
        SafetyFilter(sf.robot, dt=DT, config=SafetyFilterConfig(base_speed_sides=3))


def test_disabled_filter_only_clips_to_the_actuator_ranges(robot: RobotModel) -> None:
    off = SafetyFilter(robot, enabled=False, dt=DT)
    q = _mid_configuration()
    q[4] = robot.q_upper[4]  # at a limit: the disabled filter does not care
    result = off.filter(q, np.array([0.3, 0.0, 0.5, 2.0, -0.1]), np.zeros(5))
    np.testing.assert_allclose(result.u, [0.22, 0.0, 0.2, 1.2, -0.1])


def test_the_environment_gives_each_robot_its_partner_in_its_own_frame() -> None:
    scenario = load_scenario(scenarios_dir() / "train.toml")
    options = {"keep_out": {"distance": 0.6}}
    scenario = scenario.replace(safety_filter=dataclasses.replace(scenario.safety_filter, options=options))
    env = TransportEnv(scenario, num_envs=2)
    env.reset(seed=0)
    q = env._robot_q().copy()
    (R0, p0), (R1, p1) = (robot.world_from_robot() for robot in env.scene.robots)
    home = env.partner_bases(q)
    # at home the robots face each other: each sees the other's origin where the placement puts it
    np.testing.assert_allclose(home[:, 0], np.tile(R0.T @ (p1 - p0), (2, 1)), atol=1e-9)
    np.testing.assert_allclose(home[:, 1], np.tile(R1.T @ (p0 - p1), (2, 1)), atol=1e-9)
    assert home[0, 0, 0] == pytest.approx(2.0 * scenario.robots.standoff)  # straight ahead, across the table
    np.testing.assert_allclose(home[:, 0], home[:, 1], atol=1e-9)  # the placement is symmetric under the turn by pi
    q[:, 0, 1] = 0.1  # robot 0 slides 0.1 m to its left: robot 1 (turned by pi) sees it 0.1 m further right
    moved = env.partner_bases(q)
    np.testing.assert_allclose(moved[:, 1] - home[:, 1], np.tile([0.0, -0.1, 0.0], (2, 1)), atol=1e-9)
    np.testing.assert_allclose(moved[:, 0], home[:, 0], atol=1e-12)  # robot 0's own origin frame did not move
    out = env.step(np.zeros((2, 2, 6)))
    assert np.all(out.info["filter_status"] == FilterStatus.OK)
    env.close()
