"""Stop and slow-down zones and the latched emergency stop: hand-computed geometry and the environment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.config.schema import ScenarioError
from hybrid_transport.deploy.safety_zones import (
    BASE_RADIUS,
    ESTOP_GRASP_DRIFT,
    ESTOP_NONE,
    ESTOP_REASONS,
    ZONE_FREE,
    ZONE_SLOW,
    ZONE_STOP,
    Zone,
    ZoneMonitor,
    parse_zones,
)
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv

TABLE = np.array([0.35, 0.25])
FAR_EE = np.array([[[0.0, -1.0, 1.0], [0.0, 1.0, 1.0]]])


def _bases(x0: float, x1: float = 2.0) -> np.ndarray:
    return np.array([[[x0, 0.0], [x1, 0.0]]])


def _run(monitor: ZoneMonitor, command: np.ndarray, base_xy: np.ndarray, yaw=(0.0, np.pi), ee=FAR_EE, grasp=False):
    return monitor(command, base_xy, np.array([yaw]), ee, np.array([grasp]), TABLE)


def test_table_zone_slows_then_stops_an_approaching_base_and_lets_it_back_off() -> None:
    monitor = ZoneMonitor({"table": Zone(slow=0.15, stop=0.05, slowdown_ratio=0.3)}, num_envs=1)
    toward = np.array([[[0.2, 0.1, 0.1, 0.1, 0.1], [0.0] * 5]])  # robot 0 faces +x, the table is at +x
    edge = -TABLE[0] - BASE_RADIUS  # base centre where its footprint touches the table's edge
    free = _run(monitor, toward, _bases(edge - 0.2))
    np.testing.assert_array_equal(free, toward)
    assert monitor.zone[0, 0] == ZONE_FREE
    slowed = _run(monitor, toward, _bases(edge - 0.1))  # a 0.1 m gap: slow-down zone
    np.testing.assert_allclose(slowed[0, 0], [0.06, 0.03, 0.1, 0.1, 0.1])  # base only, direction kept
    assert monitor.zone[0, 0] == ZONE_SLOW
    stopped = _run(monitor, toward, _bases(edge - 0.04))
    np.testing.assert_array_equal(stopped[0, 0], [0.0, 0.0, 0.1, 0.1, 0.1])  # the arm still moves
    assert monitor.zone[0, 0] == ZONE_STOP
    away = -toward
    np.testing.assert_array_equal(_run(monitor, away, _bases(edge - 0.04)), away)  # backing off is allowed
    assert monitor.zone[0, 0] == ZONE_FREE


def test_bases_zone_acts_on_each_robot_approaching_its_partner() -> None:
    monitor = ZoneMonitor({"bases": Zone(slow=0.3, stop=0.1, slowdown_ratio=0.5)}, num_envs=1)
    # bases 2 r + 0.2 m apart along x; robot 0 (yaw 0) drives +x towards robot 1, robot 1 (yaw pi) drives
    # its own +x, which is world -x: also towards robot 0
    command = np.array([[[0.2, 0.0, 0.0, 0.0, 0.0], [0.2, 0.0, 0.0, 0.0, 0.0]]])
    gap = 0.2
    out = _run(monitor, command, _bases(-1.0, -1.0 + 2 * BASE_RADIUS + gap))
    np.testing.assert_allclose(out[0, :, 0], [0.1, 0.1])
    out = _run(monitor, command, _bases(-1.0, -1.0 + 2 * BASE_RADIUS + 0.05))
    np.testing.assert_array_equal(out[0, :, 0], [0.0, 0.0])
    np.testing.assert_array_equal(monitor.zone, [[ZONE_STOP, ZONE_STOP]])


def test_grasp_drift_slows_then_latches_the_emergency_stop_with_its_reason_until_reset() -> None:
    monitor = ZoneMonitor({"grasp_drift": Zone(slow=0.02, stop=0.05, slowdown_ratio=0.25)}, num_envs=2)
    command = np.full((2, 2, 5), 0.1)
    far = np.zeros((2, 2, 2)) + np.array([[-3.0, 0.0], [3.0, 0.0]])

    def ee(distance: float) -> np.ndarray:
        return np.array([[[0.0, -distance / 2, 1.0], [0.0, distance / 2, 1.0]]] * 2)

    step = lambda d, grasp=(True, False): monitor(command, far, np.zeros((2, 2)), ee(d), np.array(grasp), TABLE)  # noqa: E731
    np.testing.assert_array_equal(step(0.60), command)  # the team grasp begins at 0.60 m: the reference
    np.testing.assert_allclose(step(0.63)[0], 0.025)  # 0.03 m apart: slowed, every component
    np.testing.assert_array_equal(step(0.63)[1], 0.1)  # environment 1 does not grasp: untouched
    assert not monitor.estop.any()
    out = step(0.66)
    np.testing.assert_array_equal(out[0], 0.0)
    assert monitor.estop.tolist() == [True, False]
    assert monitor.estop_reason.tolist() == [ESTOP_GRASP_DRIFT, ESTOP_NONE]
    assert ESTOP_REASONS[ESTOP_GRASP_DRIFT] == "end-effectors drifted apart while both grasp"
    assert monitor.estop_message[0] == "end-effectors drifted 0.060 m apart while both grasp (stop at 0.05 m)"
    assert monitor.estop_message[1] == ""
    np.testing.assert_array_equal(step(0.60)[0], 0.0)  # latched: back within the limit, still stopped
    np.testing.assert_array_equal(step(0.60, grasp=(False, False))[0], 0.0)  # and after letting go
    assert monitor.estop_message[0].startswith("end-effectors drifted 0.060 m")
    monitor.reset(np.array([True, False]))
    np.testing.assert_array_equal(step(0.60)[0], command[0])
    assert monitor.estop_message[0] == "" and monitor.estop_reason[0] == ESTOP_NONE and not monitor.estop.any()


@pytest.mark.parametrize(
    ("zones", "message"),
    [
        ({"wall": {"slow": 0.1, "stop": 0.0}}, "unknown scenario key 'command_filters.zones.wall'"),
        ({"table": {"slow": 0.1}}, "'command_filters.zones.table' needs 'stop'"),
        ({"table": {"slow": 0.1, "stop": 0.2}}, "'command_filters.zones.table.stop' = 0.2 is beyond"),
        ({"bases": {"slow": 0.3, "stop": 0.1, "slowdown_ratio": 1.5}}, "'command_filters.zones.bases.slowdown_ratio'"),
        ({"grasp_drift": {"slow": -0.1, "stop": 0.0}}, "'command_filters.zones.grasp_drift.slow'"),
        ({"grasp_drift": {"slow": 0.05, "stop": 0.02}}, "'command_filters.zones.grasp_drift.stop' = 0.02 would stop"),
    ],
)
def test_zone_limits_are_refused_naming_the_key(zones: dict, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_zones(zones)


def test_zone_limits_that_fit_are_accepted() -> None:
    zones = parse_zones({"table": {"slow": 0.15, "stop": 0.05}, "grasp_drift": {"slow": 0.02, "stop": 0.05}})
    assert zones["grasp_drift"] == Zone(slow=0.02, stop=0.05, slowdown_ratio=0.5)


def test_environment_base_driving_at_the_table_slows_stops_short_and_reports_it(scenario) -> None:
    zones = {"table": {"slow": 0.15, "stop": 0.05, "slowdown_ratio": 0.3}}
    section = dataclasses.replace(scenario.command_filters, enabled=True, chain={}, zones=zones)
    env = TransportEnv(scenario.replace(command_filters=section), num_envs=1)
    env.reset(seed=0)
    forward = np.zeros((1, 2, 6))
    forward[0, :, 0] = 1.0  # both robots drive their base straight at the table
    seen = set()
    for _ in range(60):
        out = env.step(forward)
        seen.update(out.info["zone"][0].tolist())
        assert not out.info["estop"].any() and out.info["estop_reason"][0] == ESTOP_NONE
    assert seen == {ZONE_FREE, ZONE_SLOW, ZONE_STOP}
    np.testing.assert_allclose(out.info["applied_command"][0, :, 0], 0.0, atol=1e-9)  # stopped
    bases = env._world_bases(env._robot_q())[0, :, 0]
    gaps = np.abs(bases) - TABLE[0] - BASE_RADIUS
    assert np.all(gaps > 0.0)  # stopped short of the table (braking within the QP's acceleration limit)
    env.close()


def test_environment_dropped_commands_fire_the_watchdog_and_stop_the_robots(scenario) -> None:
    dt = scenario.sim.control_period
    chain = {"latency": {"delay": dt, "drop_probability": 0.7, "seed": 3}, "watchdog": {"velocity_timeout": dt}}
    section = dataclasses.replace(scenario.command_filters, enabled=True, chain=chain)
    env = TransportEnv(scenario.replace(command_filters=section), num_envs=2)
    env.reset(seed=0)
    up = np.zeros((2, 2, 6))
    up[..., 2] = 0.5
    fired, lift = [], []
    for _ in range(40):
        out = env.step(up)
        fired.append(out.info["watchdog_stop"])
        lift.append(out.info["applied_command"][..., 2])
    fired, lift = np.array(fired), np.abs(np.array(lift))
    assert fired.any() and not fired.all()  # seeded drops: it fires in training, and recovers
    # where the watchdog stops a robot the QP gets a zero reference: the lift only slows down
    slowing = fired[1:]
    assert np.all(lift[1:][slowing] <= lift[:-1][slowing] + 1e-12)
    assert np.any(lift[1:][slowing] < lift[:-1][slowing] - 1e-6)
    env.close()


def test_environment_emergency_stop_latches_on_grasp_drift_and_says_why() -> None:
    """A scripted carry of the bar with a zero drift tolerance: the first drift after the team grasp latches
    the emergency stop, which holds (zero references, so the QP brakes to rest) until the episode ends."""
    from controllers.scripted import ScriptedController

    seen = load_scenario(scenarios_dir() / "eval_seen.toml")
    zones = {"grasp_drift": {"slow": 0.0, "stop": 0.0}}
    section = dataclasses.replace(seen.command_filters, enabled=True, chain={}, zones=zones)
    objects = dataclasses.replace(seen.objects, names=("bar",))
    env = TransportEnv(seen.replace(command_filters=section, objects=objects), num_envs=1)
    controller = ScriptedController(seen.sim.control_period)
    out = env.reset(seed=21)
    controller.reset(1)
    latched_at = None
    for t in range(env.episode_steps - 1):
        out = env.step(controller.act(out.obs))
        if latched_at is None and out.info["estop"][0]:
            latched_at = t
        if latched_at is not None:
            assert out.info["estop"][0] and out.info["estop_reason"][0] == ESTOP_GRASP_DRIFT
            np.testing.assert_array_equal(out.info["zone"][0], [ZONE_STOP, ZONE_STOP])
    assert latched_at is not None, "the team never grasped"
    assert env.zone_monitor.estop_message[0].startswith("end-effectors drifted ")
    assert "apart while both grasp (stop at 0 m)" in env.zone_monitor.estop_message[0]
    np.testing.assert_allclose(out.info["applied_command"][0], 0.0, atol=1e-9)  # braked to rest
    env.close()
