"""Sensor models: sampling instants, hold, latency in seconds, noise and bias statistics, the shared motion-capture
reading, seeding, and the environment's observation built from them."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from hybrid_transport.config.scenario import SensorsSection
from hybrid_transport.config.schema import ScenarioError
from hybrid_transport.deploy.sensor_models import (
    ForceSensorConfig,
    ForceSensorModel,
    MotionCaptureConfig,
    MotionCaptureModel,
    SampleAndHold,
    parse_sensors,
    perturb_orientation,
)
from hybrid_transport.sim.quaternions import quat_to_matrix
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.observations import OBS_SLICES, ternary_force

DT = 0.005


def _with_sensors(scenario, *, control_period: float | None = None, **tables):
    sim = scenario.sim if control_period is None else dataclasses.replace(scenario.sim, control_period=control_period)
    return scenario.replace(sensors=SensorsSection(**tables), sim=sim)


def _steps(sensor: SampleAndHold, substeps: int, count: int) -> list[float]:
    """The observed value after each of ``count`` control steps of ``substeps`` instants, from the instant 0 on, when
    the reading at instant n is n itself (so the value names the sample instant it came from); -1 before that."""
    sensor.reset(np.array([0]), np.array([[-1.0]]))
    values = []
    for step in range(count):
        first = np.array([step * substeps])
        readings = (first[0] + np.arange(substeps, dtype=float)).reshape(1, substeps, 1)
        sensor.update(first, readings, lambda samples, env: samples)
        values.append(float(sensor.value[0, 0]))
    return values


def test_a_60_hz_sensor_samples_at_the_first_physics_instant_of_each_period_and_holds_in_between():
    values = _steps(SampleAndHold(1, 1, rate=60.0, latency=0.0, timestep=DT), substeps=1, count=200)
    changes = [n for n in range(200) if n == 0 or values[n] != values[n - 1]]
    # samples at 0, 20, 35, 50, 70, 85, 100 ms: the first 5 ms instant at or after k / 60 s
    assert changes[:8] == [0, 4, 7, 10, 14, 17, 20, 24]
    assert len(changes) == 60  # one second: 60 samples, never two within 15 ms
    assert min(np.diff(changes)) == 3
    for n in range(200):  # between samples the value is the last sample's reading
        assert values[n] == max(c for c in changes if c <= n)


def test_a_sensor_slower_than_the_control_rate_holds_its_value_across_control_steps():
    values = _steps(SampleAndHold(1, 1, rate=10.0, latency=0.0, timestep=DT), substeps=10, count=6)
    assert values == [0.0, 0.0, 20.0, 20.0, 40.0, 40.0]


def test_a_slow_sensor_with_latency_keeps_its_timeline_through_steps_without_a_sample():
    """Every 90 ms (18 physics steps) with a 20 ms latency: the sample of instant 18 arrives during the step of
    instants 20 to 29, which takes none."""
    sensor = SampleAndHold(1, 1, rate=1.0 / 0.09, latency=0.02, timestep=DT)
    assert _steps(sensor, substeps=10, count=6) == [0.0, 0.0, 18.0, 36.0, 36.0, 54.0]


def test_a_sensor_at_the_physics_rate_reads_the_last_substep():
    values = _steps(SampleAndHold(1, 1, rate=200.0, latency=0.0, timestep=DT), substeps=10, count=3)
    assert values == [9.0, 19.0, 29.0]


@pytest.mark.parametrize(
    "latency, expected",
    [
        (0.02, [6.0, 16.0, 26.0]),  # 4 physics steps: the sample of n_obs - 4
        (0.012, [7.0, 17.0, 27.0]),  # 2.4 steps, rounded up to 3
        (0.12, [-1.0, -1.0, 6.0]),  # longer than a control period: the pre-episode reading until the first arrives
    ],
)
def test_latency_is_in_seconds(latency, expected):
    assert _steps(SampleAndHold(1, 1, rate=200.0, latency=latency, timestep=DT), substeps=10, count=3) == expected


def test_per_environment_latencies_observe_each_its_own_instant():
    """Three environments at the physics rate with latencies 0, 0.02 and 0.012 s (lags 1, 4 and 3 instants) in one
    history: each observes what a sensor of its own latency does (test_latency_is_in_seconds)."""
    sensor = SampleAndHold(3, 1, rate=200.0, latency=0.0, timestep=DT)
    sensor.reserve(0.02)
    sensor.set_latency(np.arange(3), [0.0, 0.02, 0.012])
    sensor.reset(np.arange(3), np.full((3, 1), -1.0))
    values = []
    for step in range(3):
        first = np.full(3, step * 10)
        readings = np.broadcast_to((first[0] + np.arange(10.0)).reshape(1, 10, 1), (3, 10, 1))
        sensor.update(first, readings, lambda samples, env: samples)
        values.append(sensor.value[:, 0].copy())
    np.testing.assert_array_equal(np.array(values).T, [[9.0, 19.0, 29.0], [6.0, 16.0, 26.0], [7.0, 17.0, 27.0]])
    with pytest.raises(ValueError, match="reserve"):
        sensor.set_latency(np.array([0]), [0.05])


def test_per_environment_force_noise_and_bias_bounds():
    n = 3000
    sensor = ForceSensorModel(ForceSensorConfig(enabled=True, rate=200.0, noise=0.3, bias=0.5), 2 * n, DT)
    sensor.seed(5)
    half = np.arange(n, 2 * n)
    sensor.set_rows(half, noise=np.full(n, 0.0), bias=np.full(n, 2.0))  # the second half: no noise, wider bias
    sensor.reset(np.arange(2 * n), np.zeros((2 * n, 2, 6)))
    assert np.abs(sensor.bias[:n]).max() <= 0.5 and np.abs(sensor.bias[n:]).max() > 1.9
    assert sensor.bias[n:].std() == pytest.approx(2.0 / np.sqrt(3.0), rel=0.02)
    sensor.update(np.zeros(2 * n, dtype=np.int64), np.full((2 * n, 10, 2, 6), 2.0))
    error = sensor.value.reshape(2 * n, 12) - 2.0 - sensor.bias
    assert error[:n].std() == pytest.approx(0.3, rel=0.03)
    np.testing.assert_allclose(error[n:], 0.0, atol=1e-12)
    sensor.set_rows(half, bias=np.zeros(n))
    sensor.reset(half, np.zeros((n, 2, 6)))
    np.testing.assert_array_equal(sensor.bias[n:], 0.0)  # a zero bound clears the last episode's bias


def test_per_environment_motion_capture_noise():
    n = 2000
    config = MotionCaptureConfig(enabled=True, rate=200.0, position_noise=0.002, orientation_noise=0.0)
    capture = MotionCaptureModel(config, 2 * n, DT)
    capture.set_rows(np.arange(n), position_noise=np.zeros(n), orientation_noise=np.full(n, 0.01))
    reading = MotionCaptureModel.reading(np.zeros((2 * n, 3)), np.tile([1.0, 0, 0, 0], (2 * n, 1)),
                                         np.zeros((2 * n, 2, 3)), np.tile([1.0, 0, 0, 0], (2 * n, 2, 1)))
    capture.reset(np.arange(2 * n), reading)
    obj_pos, obj_quat, _, _ = capture.poses()
    np.testing.assert_array_equal(obj_pos[:n], 0.0)
    assert obj_pos[n:].std() == pytest.approx(0.002, rel=0.05)
    angle = 2.0 * np.arccos(np.clip(np.abs(obj_quat[:, 0]), 0.0, 1.0))
    assert np.mean(angle[:n] ** 2) == pytest.approx(3.0 * 0.01**2, rel=0.1) and np.all(angle[n:] < 1e-7)


def test_force_noise_and_bias_have_the_configured_statistics_and_the_same_seed_gives_the_same_draws():
    n = 4000
    config = ForceSensorConfig(enabled=True, rate=200.0, noise=0.3, bias=0.5)

    def run(seed):
        sensor = ForceSensorModel(config, n, DT)
        sensor.seed(seed)
        sensor.reset(np.arange(n), np.zeros((n, 2, 6)))
        bias = sensor.bias.copy()
        values = []
        for step in range(3):
            sensor.update(np.full(n, 10 * step), np.full((n, 10, 2, 6), 2.0))
            values.append(sensor.value.copy())
        return bias, np.array(values)

    bias, values = run(7)
    assert np.abs(bias).max() <= 0.5
    assert bias.mean() == pytest.approx(0.0, abs=0.01)
    assert bias.std() == pytest.approx(0.5 / np.sqrt(3.0), rel=0.02)  # U[-b, b]
    error = values - 2.0 - bias.reshape(n, 2, 6)  # the bias is constant over the episode
    assert error.mean() == pytest.approx(0.0, abs=0.005)
    assert error.std() == pytest.approx(0.3, rel=0.02)
    again_bias, again = run(7)
    np.testing.assert_array_equal(again_bias, bias)
    np.testing.assert_array_equal(again, values)
    assert not np.array_equal(run(8)[1], values)


def _random_quats(rng, shape):
    quat = rng.standard_normal((*shape, 4))
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def test_orientation_perturbation_turns_by_the_rotation_vector_norm():
    rng = np.random.default_rng(0)
    quat = _random_quats(rng, (50,))
    omega = rng.uniform(-0.5, 0.5, (50, 3))
    turned = perturb_orientation(quat, omega)
    angle = 2.0 * np.arccos(np.clip(np.abs(np.sum(quat * turned, axis=-1)), 0.0, 1.0))
    np.testing.assert_allclose(angle, np.linalg.norm(omega, axis=-1), atol=1e-7)
    # in the body frame: R(turned) = R(quat) R(omega)
    axis = omega / np.linalg.norm(omega, axis=-1, keepdims=True)
    half = np.linalg.norm(omega, axis=-1, keepdims=True) / 2
    turn = np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)
    np.testing.assert_allclose(quat_to_matrix(turned), quat_to_matrix(quat) @ quat_to_matrix(turn), atol=1e-12)
    np.testing.assert_array_equal(perturb_orientation(quat, np.zeros((50, 3))), quat)


def test_motion_capture_noise_has_the_configured_statistics():
    n, position_noise, orientation_noise = 3000, 0.002, 0.01
    config = MotionCaptureConfig(enabled=True, rate=200.0, position_noise=position_noise,
                                 orientation_noise=orientation_noise)
    rng = np.random.default_rng(1)
    obj_pos, ee_pos = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 2, 3))
    obj_quat, ee_quat = _random_quats(rng, (n,)), _random_quats(rng, (n, 2))
    reading = MotionCaptureModel.reading(obj_pos, obj_quat, ee_pos, ee_quat)
    capture = MotionCaptureModel(config, n, DT)
    capture.seed(3)
    capture.reset(np.arange(n), reading)
    capture.update(np.zeros(n, dtype=np.int64), np.repeat(reading[:, None], 10, axis=1))
    seen_obj_pos, seen_obj_quat, seen_ee_pos, seen_ee_quat = capture.poses()
    position_error = np.concatenate([(seen_obj_pos - obj_pos)[:, None], seen_ee_pos - ee_pos], axis=1)
    assert position_error.mean() == pytest.approx(0.0, abs=5e-5)
    assert position_error.std() == pytest.approx(position_noise, rel=0.02)
    quats = np.concatenate([seen_obj_quat[:, None], seen_ee_quat], axis=1)
    truth = np.concatenate([obj_quat[:, None], ee_quat], axis=1)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=-1), 1.0, atol=1e-12)
    angle = 2.0 * np.arccos(np.clip(np.abs(np.sum(quats * truth, axis=-1)), 0.0, 1.0))
    assert np.mean(angle**2) == pytest.approx(3.0 * orientation_noise**2, rel=0.05)  # E|omega|^2 = 3 sigma^2


def test_scenario_sensor_tables_are_checked():
    assert parse_sensors({}, {}, DT).force == ForceSensorConfig()
    assert parse_sensors({"enabled": True}, {}, DT).force.rate == 60.0
    with pytest.raises(ScenarioError, match=r"'sensors.motion_capture.rate' = 500 Hz is above the physics rate: "
                                            r"allowed \(0, 200\] Hz"):
        parse_sensors({}, {"rate": 500.0}, DT)
    with pytest.raises(ScenarioError, match=r"'sensors.force.latency' = 2.0 is out of range: allowed \[0.0, 1.0\]"):
        parse_sensors({"latency": 2.0}, {}, DT)


# ------------------------------------------------------------------------------------------------ environment


def _zero_actions(env):
    return np.zeros((env.num_envs, 2, 6))


def test_the_environments_force_sensor_changes_at_most_at_its_rate_and_gives_the_ternary_signal(scenario):
    """Control at the physics rate, so that every physics instant is observed: a 60 Hz sensor's value changes 60
    times a second, and the observation's ternary signal is that of the consecutive sensed values."""
    force = {"enabled": True, "rate": 60.0, "noise": 0.5, "bias": 0.2}
    fast = _with_sensors(scenario, control_period=DT, force=force)
    # the filter's acceleration limits let a 50 ms step reach its speed polygon; a 5 ms step needs ten times them
    options = {"max_acceleration": [5.0, 5.0, 4.0, 25.0, 30.0]}
    fast = fast.replace(safety_filter=dataclasses.replace(scenario.safety_filter, options=options))
    with TransportEnv(fast, num_envs=1) as env:
        env.reset(seed=0)
        previous = env.force_sensor.value.copy()
        changes, ternary_nonzero = [], 0
        for step in range(200):
            out = env.step(_zero_actions(env))
            sensed = env.force_sensor.value.copy()
            if not np.array_equal(sensed, previous):
                changes.append(step)
            expected = ternary_force(sensed, previous, scenario.observation.force_threshold)
            np.testing.assert_array_equal(out.obs[..., OBS_SLICES["force_ternary"]], expected)
            ternary_nonzero += int(np.abs(expected).sum() > 0)
            previous = sensed
    assert changes[:4] == [0, 4, 7, 10] and len(changes) == 60
    assert ternary_nonzero > 0  # the noise (0.5 N against a 0.5 N threshold) shows in the signal


def test_a_force_sensor_slower_than_the_control_rate_holds_and_reads_no_change_in_between(scenario):
    force = {"enabled": True, "rate": 10.0, "noise": 2.0}
    with TransportEnv(_with_sensors(scenario, force=force), num_envs=2) as env:
        env.reset(seed=1)
        values, ternary = [], []
        for _ in range(6):
            out = env.step(_zero_actions(env))
            values.append(env.force_sensor.value.copy())
            ternary.append(out.obs[..., OBS_SLICES["force_ternary"]])
    for step in (1, 3, 5):  # a 10 Hz sample every second 50 ms step
        np.testing.assert_array_equal(values[step], values[step - 1])
        assert not np.abs(ternary[step]).any()
        assert not np.array_equal(values[step], values[step - 2])


def test_motion_capture_latency_in_seconds_observes_the_state_that_long_ago(scenario):
    """At the physics rate, without noise, a latency of one control period (0.05 s) observes the poses of the
    state the step started from."""
    capture = {"enabled": True, "rate": 200.0, "latency": 0.05}
    with TransportEnv(_with_sensors(scenario, motion_capture=capture), num_envs=2) as env:
        env.reset(seed=2)
        rng = np.random.default_rng(0)
        adr = env._qpos_offset + env._obj_adr
        for _ in range(10):
            started = [mujoco.MjData(model) for model in env.models]
            for k, data in enumerate(started):
                mujoco.mj_setState(env.models[k], data, env._state[k], mujoco.mjtState.mjSTATE_FULLPHYSICS)
                mujoco.mj_forward(env.models[k], data)
            started_ee = np.array([[d.site_xpos[r.ee_site] for r in env.scene.robots] for d in started])
            started_obj = env._state[:, adr : adr + 3].copy()
            env.step(rng.uniform(-1, 1, (2, 2, 6)))
            obj_pos, _, ee_pos, _ = env.motion_capture.poses()
            np.testing.assert_array_equal(obj_pos, started_obj)
            np.testing.assert_allclose(ee_pos, started_ee, atol=1e-12)
        now = env._kinematics()["ee_pos"]
        assert np.linalg.norm(now - ee_pos, axis=-1).min() > 1e-3  # the arms moved during the last 0.05 s


def test_both_robots_observe_one_noisy_motion_capture_reading(scenario):
    capture = {"enabled": True, "position_noise": 0.01, "orientation_noise": 0.05, "latency": 0.01}
    with TransportEnv(_with_sensors(scenario, motion_capture=capture), num_envs=3) as env:
        env.reset(seed=3)
        rng = np.random.default_rng(1)
        for _ in range(5):
            out = env.step(rng.uniform(-1, 1, (3, 2, 6)))
        obj_pos, _, ee_pos, ee_quat = env.motion_capture.poses()
        kin = env._kinematics()
    for robot in range(2):
        # the goal vector is (goal - observed object) in the robot's base frame: turned back, the capture's reading
        yaw = env._placement_yaw[robot] + kin["q"][:, robot, 2]
        c, s = np.cos(yaw), np.sin(yaw)
        g = out.obs[:, robot, OBS_SLICES["goal_vector"]].astype(float)
        world = np.column_stack([c * g[:, 0] - s * g[:, 1], s * g[:, 0] + c * g[:, 1], g[:, 2]])
        np.testing.assert_allclose(env.goal - world, obj_pos, atol=1e-5)
        # the object in the end-effector frame: the same reading, seen from this robot's captured end-effector
        in_ee = np.einsum("nji,nj->ni", quat_to_matrix(ee_quat[:, robot]), obj_pos - ee_pos[:, robot])
        np.testing.assert_allclose(out.obs[:, robot, OBS_SLICES["object_pos_in_ee"]], in_ee, atol=1e-5)
    assert np.linalg.norm(obj_pos - kin["obj_pos"], axis=1).min() > 1e-4  # the reading is noisy


def test_ideal_sensors_observe_exactly_what_the_model_free_observation_does(scenario):
    """At the physics rate without noise, bias or latency, both models read the measured instant."""
    ideal = _with_sensors(scenario, force={"enabled": True, "rate": 200.0},
                          motion_capture={"enabled": True, "rate": 200.0})
    actions = np.random.default_rng(4).uniform(-1, 1, (30, 2, 2, 6))
    observations = []
    for current in (scenario, ideal):
        with TransportEnv(current, num_envs=2) as env:
            steps = [env.reset(seed=5).obs] + [env.step(a).obs for a in actions]
        observations.append(np.array(steps))
    np.testing.assert_allclose(observations[1], observations[0], rtol=0.0, atol=1e-6)
    discrete = np.r_[OBS_SLICES["fingers_closed"], OBS_SLICES["force_ternary"]]
    np.testing.assert_array_equal(observations[1][..., discrete], observations[0][..., discrete])
    assert np.abs(observations[0][..., OBS_SLICES["force_ternary"]]).sum() > 0  # forces did change


def test_noisy_sensors_are_seeded(scenario):
    noisy = _with_sensors(scenario, force={"enabled": True, "noise": 1.0, "bias": 1.0},
                          motion_capture={"enabled": True, "position_noise": 0.01, "orientation_noise": 0.02})
    actions = np.random.default_rng(6).uniform(-1, 1, (8, 2, 2, 6))

    def run(seed):
        with TransportEnv(noisy, num_envs=2) as env:
            return np.array([env.reset(seed=seed).obs] + [env.step(a).obs for a in actions])

    np.testing.assert_array_equal(run(9), run(9))
    assert not np.array_equal(run(9), run(10))
