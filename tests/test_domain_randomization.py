"""Domain randomization: per-episode draws within their ranges, per environment, seeded, written into the chain and
the sensor models; a drawn delay delays as that delay does; the nominal point reproduces the environment without
randomization; ranges of what the scenario lacks are refused naming the key."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hybrid_transport.config.scenario import CommandFiltersSection, load_scenario, with_deployment
from hybrid_transport.config.schema import InputError
from hybrid_transport.deploy.domain_randomization import (
    PARAMETERS,
    DomainRandomizationSettings,
    ForceRanges,
    LatencyRanges,
    LowpassRanges,
    MotionCaptureRanges,
    ServoRanges,
)
from hybrid_transport.kinematics.robot_model import VELOCITY_SCALE
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv

SETTINGS = DomainRandomizationSettings(
    deployment="real_robot.toml",
    latency=LatencyRanges(delay=(0.01, 0.09), jitter=(0.0, 0.03), drop_probability=(0.0, 0.1)),
    force=ForceRanges(noise=(0.05, 0.2), bias=(0.0, 1.0), latency=(0.0, 0.04)),
    motion_capture=MotionCaptureRanges(position_noise=(0.0, 0.001), orientation_noise=(0.0, 0.01),
                                       latency=(0.005, 0.03)),
    servo=ServoRanges(kp=(0.6, 1.4)),
)


@pytest.fixture(scope="module")
def train():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    return scenario.replace(sim=dataclasses.replace(scenario.sim, threads=1))


@pytest.fixture(scope="module")
def real_robot():
    return load_scenario(scenarios_dir() / "real_robot.toml")


@pytest.fixture(scope="module")
def training(train, real_robot):
    """train.toml through real_robot.toml's chain and sensors."""
    return with_deployment(train, real_robot)


def _lag(latency: np.ndarray, timestep: float) -> np.ndarray:
    return np.array([max(1, math.ceil(value / timestep - 1e-9)) for value in latency])


def test_every_episode_draws_each_parameter_within_its_range_per_environment(training):
    with TransportEnv(training, num_envs=6, domain_randomization=SETTINGS) as env:
        env.reset(seed=3)
        values = {name: column.copy() for name, column in env.randomizer.values.items()}
        assert tuple(values) == tuple(name for name in PARAMETERS if name in SETTINGS.ranges())
        for name, (low, high) in SETTINGS.drawn().items():
            assert (low <= values[name]).all() and (values[name] <= high).all(), name
            assert len(set(values[name])) == 6, name  # every environment its own
        # ... written into the link (both robots of an environment alike) and the sensor models
        link = env.command_filters.named("latency").row_parameters
        for key in ("delay", "jitter", "drop_probability"):
            np.testing.assert_allclose(link[key], np.repeat(values[f"latency.{key}"][:, None], 2, axis=1), atol=1e-9)
        dt = training.sim.timestep
        np.testing.assert_array_equal(env.force_sensor.noise, values["force.noise"])
        np.testing.assert_array_equal(env.force_sensor.bias_range, values["force.bias"])
        assert (np.abs(env.force_sensor.bias) <= values["force.bias"][:, None]).all()
        np.testing.assert_array_equal(env.force_sensor.timing.lag, _lag(values["force.latency"], dt))
        np.testing.assert_array_equal(env.motion_capture.position_noise, values["motion_capture.position_noise"])
        np.testing.assert_array_equal(env.motion_capture.orientation_noise,
                                      values["motion_capture.orientation_noise"])
        np.testing.assert_array_equal(env.motion_capture.timing.lag, _lag(values["motion_capture.latency"], dt))
        # the servo ranges: kp from the section, kv and damping the training scenario's own (the deployment lends
        # its chain and sensors only)
        assert env.servo_variation.ranges == {"kp": (0.6, 1.4), "kv": training.randomization.servo_kv,
                                              "damping": training.randomization.joint_damping}
        # the next episodes draw anew: a redraw of environments 1 and 4 changes theirs only
        redrawn = np.zeros(6, dtype=bool)
        redrawn[[1, 4]] = True
        env.randomizer.draw(redrawn)
        for name in values:
            assert (env.randomizer.values[name][redrawn] != values[name][redrawn]).all(), name
            np.testing.assert_array_equal(env.randomizer.values[name][~redrawn], values[name][~redrawn])


def test_an_episode_that_ends_starts_the_next_with_new_draws(training):
    short = training.replace(task=dataclasses.replace(training.task, episode_seconds=0.1))
    with TransportEnv(short, num_envs=2, domain_randomization=SETTINGS) as env:
        env.reset(seed=0)
        first = {name: column.copy() for name, column in env.randomizer.values.items()}
        env.step(np.zeros((2, 2, 6)))
        assert env.step(np.zeros((2, 2, 6))).done.all()
        for name, column in env.randomizer.values.items():
            assert (column != first[name]).all(), name


def test_the_same_seed_gives_the_same_draws_and_leaves_the_episodes_alone(training):
    actions = np.random.default_rng(0).uniform(-1, 1, (15, 3, 2, 6))

    def run(seed, randomization=SETTINGS):
        with TransportEnv(training, num_envs=3, domain_randomization=randomization) as env:
            out = env.reset(seed=seed)
            draws = {} if env.randomizer is None else {k: v.copy() for k, v in env.randomizer.values.items()}
            observations = [out.obs]
            for action in actions:
                observations.append(env.step(action).obs)
            return draws, np.array(observations), [p.object_name for p in env.episode_params], env.episode_params

    draws, obs, _, params = run(5)
    again_draws, again_obs, _, _ = run(5)
    for name in draws:
        np.testing.assert_array_equal(again_draws[name], draws[name])
    np.testing.assert_array_equal(again_obs, obs)
    other, _, _, _ = run(6)
    assert all((other[name] != draws[name]).all() for name in draws)
    # the draws come from a stream of their own: the episodes' objects, masses, frictions and tables are unchanged
    assert run(5, None)[3] == params


def test_a_drawn_delay_delays_the_applied_command_as_that_delay_does(train):
    """A chain with only the link, no safety filter: the command applied at step n is f x_{n-K-1} + (1 - f) x_{n-K}
    for the environment's drawn delay (K + f) dt (the ramp x_n before it started: 0)."""
    link = CommandFiltersSection(enabled=True, chain={"latency": {"delay": 0.0}})
    scenario = train.replace(command_filters=link)
    settings = DomainRandomizationSettings(latency=LatencyRanges(delay=(0.0, 0.15)))
    dt = scenario.sim.control_period
    ramp = np.zeros((12, 2, 6))
    ramp[:, :, 2:5] = (np.arange(1, 13) / 20.0)[:, None, None]  # arm rates only: the base's circle clip stays out
    commands = ramp[..., :5] * VELOCITY_SCALE
    with TransportEnv(scenario, num_envs=4, safety_filter=False, domain_randomization=settings) as env:
        env.reset(seed=2)
        delays = env.randomizer.values["latency.delay"].copy()
        applied = np.array([env.step(np.broadcast_to(a, (4, 2, 6))).info["applied_command"] for a in ramp])
    assert len(set(delays)) == 4
    sent = np.concatenate([np.zeros((4, 2, 5)), commands])  # x_{-4..-1} = 0, then x_0, x_1, ...
    for k, delay in enumerate(delays):
        periods = round(delay / dt, 9)
        whole, fraction = int(math.floor(periods)), periods - math.floor(periods)
        for n in range(len(ramp)):
            expected = fraction * sent[n - whole - 1 + 4] + (1.0 - fraction) * sent[n - whole + 4]
            np.testing.assert_allclose(applied[n, k], expected, rtol=0, atol=1e-12, err_msg=f"env {k} step {n}")


def test_ranges_at_the_nominal_values_reproduce_the_unrandomized_environment(training, real_robot):
    """Every range a point at real_robot.toml's value (and its servo ranges on both sides): the randomized path gives
    the same numbers, bit for bit."""
    chain, sensors = real_robot.command_filters.chain, real_robot.sensor_settings()
    training = training.replace(randomization=real_robot.randomization)

    def point(value):
        return (value, value)

    latency = chain["latency"]
    nominal = DomainRandomizationSettings(
        latency=LatencyRanges(delay=point(latency["delay"]), jitter=point(latency["jitter"]),
                              drop_probability=point(latency["drop_probability"])),
        force=ForceRanges(noise=point(sensors.force.noise), bias=point(sensors.force.bias),
                          latency=point(sensors.force.latency)),
        motion_capture=MotionCaptureRanges(position_noise=point(sensors.motion_capture.position_noise),
                                           orientation_noise=point(sensors.motion_capture.orientation_noise),
                                           latency=point(sensors.motion_capture.latency)),
        servo=ServoRanges(kp=real_robot.randomization.servo_kp, kv=real_robot.randomization.servo_kv,
                          damping=real_robot.randomization.joint_damping),
    )
    actions = np.random.default_rng(4).uniform(-1, 1, (30, 2, 2, 6))
    runs = []
    for randomization in (None, nominal):
        with TransportEnv(training, num_envs=2, domain_randomization=randomization) as env:
            out = env.reset(seed=9)
            observations, rewards = [out.obs], []
            for action in actions:
                out = env.step(action)
                observations.append(out.obs)
                rewards.append(out.reward)
            runs.append((np.array(observations), np.array(rewards)))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize(
    ("settings", "named"),
    [
        (DomainRandomizationSettings(lowpass=LowpassRanges(time_constant=(0.05, 0.2))), "lowpass.time_constant"),
        (DomainRandomizationSettings(force=ForceRanges(noise=(0.0, 0.1))), "force.noise"),
        (DomainRandomizationSettings(latency=LatencyRanges(delay=(0.0, 0.9), jitter=(0.0, 0.2))), "latency'"),
    ],
)
def test_ranges_of_what_the_training_scenario_lacks_are_refused_naming_the_key(training, train, settings, named):
    scenario = training if named != "force.noise" else train  # real_robot.toml has no lowpass, train.toml no sensors
    with pytest.raises(InputError, match=f"'domain_randomization.{named}"):
        TransportEnv(scenario, num_envs=1, domain_randomization=settings)


def test_without_the_settings_there_is_no_randomizer(training):
    with TransportEnv(training, num_envs=1) as env:
        assert env.randomizer is None
