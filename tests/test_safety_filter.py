"""The safety filter: pass-through when safe, limits never crossed, batch never raises."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from hybrid_transport.kinematics.limits import braking_velocity_bounds
from hybrid_transport.kinematics.qp import SOLVERS, QPStatus
from hybrid_transport.kinematics.robot_model import EE_FRAME, RobotModel
from hybrid_transport.kinematics.safety_filter import (
    FilterStatus,
    HalfSpaceConfig,
    KeepOutConfig,
    SafetyFilter,
    SafetyFilterConfig,
)

DT = 0.05
U_MAX = np.array([0.22, 0.22, 0.2, 1.2, 1.5])
ARM = slice(3, 6)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def sf(robot: RobotModel) -> SafetyFilter:
    return SafetyFilter(robot, dt=DT)


def _mid_configuration(yaw: float = 0.3) -> np.ndarray:
    return np.array([0.1, -0.2, yaw, 0.35, -1.3, -0.3, 0.02, 0.02])


def test_reference_passes_through_when_no_limit_is_active(robot: RobotModel, sf: SafetyFilter) -> None:
    rng = np.random.default_rng(0)
    q = _mid_configuration()
    for _ in range(50):
        u_prev = rng.uniform(-0.5, 0.5) * U_MAX
        u_ref = u_prev + rng.uniform(-1.0, 1.0, size=5) * sf.max_acceleration * DT * 0.9
        result = sf.filter(q, u_ref, u_prev)
        assert result.status is FilterStatus.OK and not result.intervened
        np.testing.assert_allclose(result.u, u_ref, atol=1e-9)
        # The QP itself (not only the pre-check) returns the reference when nothing is active.
        ik = sf.equivalent_ik()
        ik.tasks[0].set_reference(u_ref)
        solved = ik.solve(q, u_prev)
        assert solved.status is QPStatus.SOLVED
        np.testing.assert_allclose(solved.u, u_ref, atol=1e-9)


def _random_references(rng: np.random.Generator, steps: int) -> np.ndarray:
    """Piecewise-constant references, held 0.1 to 1.5 s, up to 1.3x the actuator ranges."""
    refs = np.empty((steps, 5))
    i = 0
    while i < steps:
        hold = int(rng.integers(2, 31))
        refs[i : i + hold] = rng.uniform(-1.3, 1.3, size=5) * U_MAX
        i += hold
    return refs


def _rollout(robot: RobotModel, sf: SafetyFilter, q0: np.ndarray, refs: np.ndarray):
    q = q0.copy()
    u_prev = np.zeros(5)
    qs, us, qdots, statuses = [], [], [], []
    for u_ref in refs:
        result = sf.filter(q, u_ref, u_prev)
        qdot = sf.command.joint_velocity(q, result.u)
        qs.append(q.copy())
        us.append(result.u)
        qdots.append(qdot)
        statuses.append(result.status)
        q = q + qdot * DT
        u_prev = result.u
    qs.append(q)
    return np.array(qs), np.array(us), np.array(qdots), np.array(statuses)


def test_random_references_never_cross_a_limit(robot: RobotModel) -> None:
    """10,000 steps of random references at 20 Hz: the filter keeps every limit; without it they break."""
    rng = np.random.default_rng(1)
    on, off = SafetyFilter(robot, dt=DT), SafetyFilter(robot, enabled=False, dt=DT)
    accel_step = on.max_acceleration * DT
    violations_off = 0
    for episode in range(10):
        q0 = robot.random_configuration(rng, margin=0.01)
        refs = _random_references(rng, 1000)
        qs, us, qdots, statuses = _rollout(robot, on, q0, refs)
        assert np.all(statuses == FilterStatus.OK), np.unique(statuses)
        assert np.all(qs[:, ARM] >= robot.q_lower[ARM] - 1e-6)
        assert np.all(qs[:, ARM] <= robot.q_upper[ARM] + 1e-6)
        assert np.all(np.abs(qdots) <= np.nan_to_num(robot.v_upper, posinf=1e9) + 1e-6)
        steps = np.diff(np.vstack([np.zeros(5), us]), axis=0)
        assert np.all(np.abs(steps) <= accel_step + 1e-9)
        assert np.all(qdots[:, 2] == 0.0) and np.all(qdots[:, 6:] == 0.0)  # no yaw, fingers untouched

        qs_off, _, qdots_off, _ = _rollout(robot, off, q0, refs)
        assert np.all(np.abs(qdots_off) <= np.nan_to_num(robot.v_upper, posinf=1e9) + 1e-12)  # clipped ...
        violations_off += int(
            np.sum(qs_off[:, ARM] < robot.q_lower[ARM] - 1e-6) + np.sum(qs_off[:, ARM] > robot.q_upper[ARM] + 1e-6)
        )
    assert violations_off > 100  # ... but only clipped: the same references do cross the limits


def test_whole_body_qp_keeps_the_twist_better_than_clipping(robot: RobotModel) -> None:
    """The wrist sits at its upper limit and the reference pushes it further: the other joints
    (arm flex, lift, base) take over, so the end-effector twist error beats plain clipping."""
    sf = SafetyFilter(robot, dt=DT)
    fid = robot.frame_id(EE_FRAME)
    weights = np.sqrt(np.asarray(sf.config.twist_weight))
    q = _mid_configuration(yaw=0.4)
    q[5] = robot.q_upper[5]
    u_ref = np.array([0.05, 0.0, 0.05, -0.3, 0.8])
    result = sf.filter(q, u_ref)  # no previous command: no acceleration limit
    assert result.intervened
    u_clip = u_ref.copy()
    u_clip[4] = 0.0  # clipping only zeroes the saturated joint
    robot.update(q)
    J = robot.frame_jacobian(fid) @ sf.command.selection(q)
    twist_error_qp = np.linalg.norm(weights * (J @ (result.u - u_ref)))
    twist_error_clip = np.linalg.norm(weights * (J @ (u_clip - u_ref)))
    assert result.u[4] <= 1e-9  # the wrist does not pass its limit
    assert twist_error_qp < 0.5 * twist_error_clip
    assert abs(result.u[3] - u_ref[3]) > 0.05  # the flex joint took over part of the wrist's share

    # On random saturated states the QP is never worse than clipping to the same bounds.
    rng = np.random.default_rng(2)
    for _ in range(100):
        q = robot.random_configuration(rng)
        joint = int(rng.integers(3, 6))
        q[joint] = robot.q_upper[joint] if rng.random() < 0.5 else robot.q_lower[joint]
        u_ref = rng.uniform(-1.0, 1.0, size=5) * U_MAX
        result = sf.filter(q, u_ref)
        ik = sf.equivalent_ik()
        ik.build_constraints(q)
        u_clip = np.clip(u_ref, ik.qp.lower, ik.qp.upper)
        if ik.qp.violation(u_clip) > 1e-12:
            continue  # clipping is not even feasible (base rows): nothing to compare
        robot.update(q)
        J = robot.frame_jacobian(fid) @ sf.command.selection(q)
        err_qp = np.linalg.norm(weights * (J @ (result.u - u_ref)))
        err_clip = np.linalg.norm(weights * (J @ (u_clip - u_ref)))
        cost_qp = err_qp**2 + sf.config.joint_weight * np.sum((result.u - u_ref) ** 2)
        cost_clip = err_clip**2 + sf.config.joint_weight * np.sum((u_clip - u_ref) ** 2)
        assert cost_qp <= cost_clip + 1e-9


def test_fused_filter_matches_the_composed_qp(robot: RobotModel) -> None:
    cfg = SafetyFilterConfig(half_space=HalfSpaceConfig(offset=0.35))
    sf = SafetyFilter(robot, dt=DT, config=cfg)
    ik = sf.equivalent_ik()
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(300):
        q = robot.random_configuration(rng)
        u_ref = rng.uniform(-1.3, 1.3, size=5) * U_MAX
        u_prev = rng.uniform(-1.0, 1.0, size=5) * U_MAX
        result = sf.filter(q, u_ref, u_prev)
        ik.tasks[0].set_reference(u_ref)
        composed = ik.solve(q, u_prev)
        if composed.status is QPStatus.SOLVED:
            assert result.status in (FilterStatus.OK, FilterStatus.ACCELERATION_RELAXED)
            np.testing.assert_allclose(result.u, composed.u, atol=1e-8)
            compared += 1
        else:
            assert result.status is FilterStatus.INFEASIBLE
            np.testing.assert_array_equal(result.u, 0.0)
    assert compared > 200


def test_every_solver_filters_alike(robot: RobotModel) -> None:
    rng = np.random.default_rng(4)
    states = [
        (robot.random_configuration(rng), rng.uniform(-1.3, 1.3, size=5) * U_MAX, rng.uniform(-0.3, 0.3, size=5) * U_MAX)
        for _ in range(30)
    ]
    reference = SafetyFilter(robot, dt=DT)
    expected = [reference.filter(*state) for state in states]
    for solver in SOLVERS:
        sf = SafetyFilter(robot, dt=DT, config=SafetyFilterConfig(solver=solver))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for state, want in zip(states, expected):
                got = sf.filter(*state)
                assert got.status == want.status, solver
                np.testing.assert_allclose(got.u, want.u, atol=1e-5, err_msg=solver)


def test_disabled_filter_only_clips_to_actuator_ranges(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, enabled=False, dt=DT)
    q = _mid_configuration(yaw=math.pi / 4)
    q[5] = robot.q_upper[5]  # at a limit: the disabled filter does not care
    u_ref = np.array([0.22, 0.22, 0.1, -0.5, 2.0])
    result = sf.filter(q, u_ref, np.zeros(5))  # not even the acceleration limit
    qdot = sf.command.joint_velocity(q, result.u)
    np.testing.assert_allclose(qdot[:2], [0.0, 0.22], atol=1e-12)  # world y clipped to its ctrlrange
    np.testing.assert_allclose(result.u[2:], [0.1, -0.5, 1.5])
    assert result.intervened and result.status is FilterStatus.OK
    inside = np.array([0.1, 0.05, 0.1, -0.5, 1.0])
    np.testing.assert_allclose(sf.filter(q, inside, np.zeros(5)).u, inside, atol=1e-12)


def test_acceleration_gives_way_to_a_position_limit_after_a_tracking_error(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, dt=DT)
    q = _mid_configuration()
    q[4] = robot.q_upper[4] - 0.01  # flex 1 cm from its limit ...
    u_prev = np.array([0.0, 0.0, 0.0, 1.2, 0.0])  # ... still rising at full speed
    result = sf.filter(q, u_prev, u_prev)
    assert result.status is FilterStatus.ACCELERATION_RELAXED
    assert q[4] + result.u[3] * DT <= robot.q_upper[4]  # the limit holds
    # It brakes as little as the position limit allows (no safe stop): u = beta(gap).
    a_dt = sf.max_acceleration[3] * DT
    _, beta = braking_velocity_bounds(q[4], robot.q_lower[4], robot.q_upper[4], 0.95 / DT, a_dt, 2 * 0.95 / (a_dt * DT))
    assert result.u[3] == pytest.approx(beta) and beta > 0.1
    strict = SafetyFilter(robot, dt=DT, config=SafetyFilterConfig(acceleration_yields=False))
    stopped = strict.filter(q, u_prev, u_prev)
    assert stopped.status is FilterStatus.INFEASIBLE
    np.testing.assert_array_equal(stopped.u, 0.0)


def test_past_a_limit_the_joint_returns_at_most_at_full_speed(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, dt=DT)
    q = _mid_configuration()
    q[4] = robot.q_upper[4] + 0.3  # far past: 0.95 * 0.3 / dt = 5.7 rad/s would be asked for
    result = sf.filter(q, np.zeros(5))
    assert result.status is FilterStatus.OK
    assert result.u[3] == pytest.approx(-1.2)


def test_half_space_and_keep_out_take_per_call_parameters(robot: RobotModel) -> None:
    cfg = SafetyFilterConfig(half_space=HalfSpaceConfig(offset=0.0), keep_out=KeepOutConfig(distance=0.6))
    sf = SafetyFilter(robot, dt=DT, config=cfg)
    q = _mid_configuration(yaw=0.0)
    q[:2] = 0.0
    robot.update(q)
    ee_z = robot.frame_position(robot.frame_id(EE_FRAME))[2]
    down = np.array([0.0, 0.0, -0.2, 0.0, 0.0])  # lower the lift
    assert not sf.filter(q, down, half_space_offset=ee_z - 0.1).intervened
    limited = sf.filter(q, down, half_space_offset=ee_z - 0.002)
    assert limited.intervened and limited.status is FilterStatus.OK
    robot.update(q + sf.command.joint_velocity(q, limited.u) * DT)
    assert robot.frame_position(robot.frame_id(EE_FRAME))[2] >= ee_z - 0.002 - 1e-6
    forward = np.array([0.2, 0.0, 0.0, 0.0, 0.0])
    assert not sf.filter(q, forward).intervened  # no point: no keep-out
    blocked = sf.filter(q, forward, keep_out_point=np.array([0.605, 0.0, 0.0]))
    assert blocked.u[0] * DT <= 0.005 + 1e-9


def test_batch_matches_single_calls_and_isolates_bad_rows(robot: RobotModel) -> None:
    rng = np.random.default_rng(5)
    M = 12
    q = np.array([robot.random_configuration(rng) for _ in range(M)])
    u_ref = rng.uniform(-1.3, 1.3, size=(M, 5)) * U_MAX
    u_prev = rng.uniform(-0.3, 0.3, size=(M, 5)) * U_MAX
    q[2, 4] = robot.q_upper[4] - 0.001  # row 2: strict acceleration would be infeasible here
    u_prev[2, 3] = 1.2
    u_ref[4, 1] = np.nan  # row 4: bad reference
    u_prev[5, 0] = np.inf  # row 5: bad previous command
    q[7, 3] = np.nan  # row 7: bad state
    strict = SafetyFilter(robot, dt=DT, config=SafetyFilterConfig(acceleration_yields=False))
    batch = strict.filter_batch(q, u_ref, u_prev)
    assert batch.u.shape == (M, 5) and batch.status.shape == (M,)
    assert batch.status[2] == FilterStatus.INFEASIBLE
    assert batch.status[4] == FilterStatus.INVALID_REFERENCE
    assert batch.status[5] == FilterStatus.INVALID_REFERENCE
    assert batch.status[7] == FilterStatus.INVALID_STATE
    bad = [2, 4, 5, 7]
    np.testing.assert_array_equal(batch.u[bad], 0.0)
    assert np.all(batch.intervened[bad])
    for i in set(range(M)) - set(bad):
        single = strict.filter(q[i], u_ref[i], u_prev[i])
        np.testing.assert_allclose(batch.u[i], single.u, atol=1e-12)
        assert batch.status[i] == single.status
    counts = strict.counters.by_status
    assert counts[FilterStatus.INVALID_REFERENCE] == 2 and counts[FilterStatus.INVALID_STATE] == 1
    assert counts[FilterStatus.INFEASIBLE] == 1
    assert strict.counters.calls == M + (M - len(bad))
    assert strict.counters.interventions >= len(bad)
    strict.reset_counters()
    assert strict.counters.calls == 0


def test_bad_input_raises_at_the_single_call_boundary(robot: RobotModel, sf: SafetyFilter) -> None:
    q = _mid_configuration()
    with pytest.raises(ValueError, match="u_ref"):
        sf.filter(q, np.zeros(4))
    with pytest.raises(ValueError, match="u_ref"):
        sf.filter(q, np.array([0.0, np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="u_prev"):
        sf.filter(q, np.zeros(5), np.full(5, np.inf))
    with pytest.raises(ValueError, match="q"):
        sf.filter(q[:7], np.zeros(5))
    with pytest.raises(ValueError, match="u_ref"):
        sf.filter_batch(np.tile(q, (3, 1)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="q"):
        sf.filter_batch(q, np.zeros((1, 5)))
    with pytest.raises(ValueError, match="joint_weight"):
        SafetyFilterConfig(joint_weight=0.0)
    with pytest.raises(ValueError, match="max_acceleration"):
        SafetyFilterConfig(max_acceleration=(1.0, 1.0))
    with pytest.raises(ValueError, match="dt"):
        SafetyFilter(robot, dt=0.0)


def test_a_wild_but_finite_state_gets_a_status_not_an_exception(robot: RobotModel) -> None:
    sf = SafetyFilter(robot, dt=DT)
    q = np.full((2, robot.nq), 1e300)
    q[1] = _mid_configuration()
    batch = sf.filter_batch(q, np.tile(U_MAX, (2, 1)), np.zeros((2, 5)))
    assert np.all(np.isfinite(batch.u))
    assert batch.status[1] == FilterStatus.OK
