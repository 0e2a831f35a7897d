"""Known answers for the sim-to-real command filters and the chain built from a config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_transport.deploy.command_filters import (
    DEFAULT_ORDER,
    AccelerationLimiter,
    CommandFilterChain,
    CommandLatency,
    CommandWatchdog,
    Deadband,
    LowPassFilter,
    VelocitySaturation,
)

DT = 0.05


# ------------------------------------------------------------------------------------------- saturation


def test_saturation_clips_to_symmetric_bounds_by_default() -> None:
    saturation = VelocitySaturation(max_velocity=0.5)
    command = np.array([-2.0, -0.5, -0.1, 0.0, 0.3, 0.5, 7.0])
    np.testing.assert_array_equal(saturation(command[:, None])[:, 0], [-0.5, -0.5, -0.1, 0.0, 0.3, 0.5, 0.5])


def test_saturation_per_dimension_vectors_broadcast_over_batch() -> None:
    max_velocity = np.array([0.22, 0.22, 0.2, 1.2, 1.5])
    min_velocity = np.array([-0.1, -0.22, 0.0, -1.2, -np.inf])
    saturation = VelocitySaturation(max_velocity=max_velocity, min_velocity=min_velocity)
    command = np.full((3, 2, 5), 10.0)
    command[1] = -10.0
    output = saturation(command)
    assert output.shape == (3, 2, 5)
    np.testing.assert_array_equal(output[0], np.broadcast_to(max_velocity, (2, 5)))
    np.testing.assert_array_equal(output[2], np.broadcast_to(max_velocity, (2, 5)))
    np.testing.assert_array_equal(output[1], np.broadcast_to([-0.1, -0.22, 0.0, -1.2, -10.0], (2, 5)))


# ---------------------------------------------------------------------------------- acceleration limiter


def test_accel_unit_step_ramps_at_a_dt_and_slows_down_at_d_dt() -> None:
    accel, decel = 0.3, 0.7
    limiter = AccelerationLimiter(DT, max_accel=accel, max_decel=decel)
    steps_up = math.ceil(1.0 / (accel * DT))  # 1 / 0.015 = 66.7 -> 67
    rise = np.array([limiter(np.array([1.0]))[0] for _ in range(steps_up + 3)])
    assert steps_up == 67
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], rise]))[: steps_up - 1], accel * DT, rtol=1e-9)
    assert rise[steps_up - 2] < 1.0
    np.testing.assert_array_equal(rise[steps_up - 1 :], 1.0)

    steps_down = math.ceil(1.0 / (decel * DT))  # 1 / 0.035 = 28.6 -> 29
    fall = np.array([limiter(np.array([0.0]))[0] for _ in range(steps_down + 3)])
    assert steps_down == 29
    np.testing.assert_allclose(np.diff(np.concatenate([[1.0], fall]))[: steps_down - 1], -decel * DT, rtol=1e-9)
    assert fall[steps_down - 2] > 0.0
    np.testing.assert_array_equal(fall[steps_down - 1 :], 0.0)


def test_accel_negative_direction_uses_the_same_magnitudes() -> None:
    limiter = AccelerationLimiter(DT, max_accel=0.3, max_decel=0.7)
    np.testing.assert_allclose(limiter(np.array([-1.0])), [-0.015])
    np.testing.assert_allclose(limiter(np.array([-1.0])), [-0.030])
    np.testing.assert_allclose(limiter(np.array([0.0])), [0.0])  # 0.03 < d dt = 0.035: reaches zero


def test_accel_crossing_zero_decelerates_then_accelerates_within_one_step() -> None:
    dt, accel, decel = 0.1, 1.0, 2.0
    limiter = AccelerationLimiter(dt, max_accel=accel, max_decel=decel)
    limiter.reset((1,))
    assert limiter(np.array([0.01]))[0] == pytest.approx(0.01)  # 0.01 < a dt: reached
    # 0.01 / d = 0.005 s to stop, then 0.095 s accelerating at a the other way.
    assert limiter(np.array([-1.0]))[0] == pytest.approx(-accel * (dt - 0.01 / decel), abs=1e-15)
    assert limiter(np.array([-1.0]))[0] == pytest.approx(-0.095 - accel * dt, abs=1e-15)


def test_accel_per_dimension_limits_broadcast() -> None:
    limiter = AccelerationLimiter(DT, max_accel=[0.2, 1.0, 4.0])
    output = limiter(np.ones((4, 2, 3)))
    np.testing.assert_allclose(output, np.broadcast_to([0.01, 0.05, 0.2], (4, 2, 3)))


# ------------------------------------------------------------------------------------------------ low-pass


def test_lowpass_step_response_is_one_minus_exp() -> None:
    tau = 0.3
    lowpass = LowPassFilter(DT, time_constant=tau)
    response = np.array([lowpass(np.ones((2, 2, 5)))[1, 0, 3] for _ in range(200)])
    k = np.arange(1, 201)
    np.testing.assert_allclose(response, 1.0 - np.exp(-k * DT / tau), rtol=0.0, atol=1e-12)


def test_lowpass_cutoff_hz_equals_time_constant_one_over_two_pi_fc() -> None:
    by_cutoff = LowPassFilter(DT, cutoff_hz=[2.0, 0.5])
    by_tau = LowPassFilter(DT, time_constant=[1.0 / (4.0 * np.pi), 1.0 / np.pi])
    rng = np.random.default_rng(0)
    for command in rng.normal(size=(30, 3, 2)):
        np.testing.assert_allclose(by_cutoff(command), by_tau(command), rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(by_cutoff.alpha, 1.0 - np.exp(-DT * 2.0 * np.pi * np.array([2.0, 0.5])), atol=1e-15)


# ------------------------------------------------------------------------------------------------ deadband


def test_deadband_zeroes_small_values_only() -> None:
    deadband = Deadband(deadband=[0.05, 0.0, 1.0])
    command = np.array([[-0.2, -0.049, 0.0, 0.049, 0.05, 0.3]]).T * np.ones(3)
    expected_first = [-0.2, 0.0, 0.0, 0.0, 0.05, 0.3]
    output = deadband(command)
    np.testing.assert_array_equal(output[:, 0], expected_first)
    np.testing.assert_array_equal(output[:, 1], command[:, 1])  # deadband 0 changes nothing
    np.testing.assert_array_equal(output[:, 2], 0.0)  # all |v| < 1


# ------------------------------------------------------------------------------------------------ latency


@pytest.mark.parametrize("steps", [0, 1, 3])
def test_latency_of_whole_periods_delays_by_exactly_k_steps(steps: int) -> None:
    rng = np.random.default_rng(steps)
    inputs = rng.normal(size=(20, 4, 2, 5))
    latency = CommandLatency(DT, delay=steps * DT)
    outputs = np.array([latency(x) for x in inputs])
    np.testing.assert_array_equal(outputs[:steps], 0.0)
    np.testing.assert_allclose(outputs[steps:], inputs[: len(inputs) - steps], rtol=0, atol=1e-15)


def test_latency_of_a_fractional_period_blends_the_two_commands_in_force() -> None:
    """delay = 1.4 dt: command n arrives 0.4 dt into period n + 1, so y = 0.4 x_{n-2} + 0.6 x_{n-1}."""
    latency = CommandLatency(DT, delay=1.4 * DT)
    inputs = [1.0, 2.0, 4.0, 8.0, 16.0]
    outputs = [latency(np.array([x]))[0] for x in inputs]
    expected = [0.0, 0.6 * 1.0, 0.4 * 1.0 + 0.6 * 2.0, 0.4 * 2.0 + 0.6 * 4.0, 0.4 * 4.0 + 0.6 * 8.0]
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)


def test_latency_jitter_and_drops_are_seeded_and_bounded() -> None:
    inputs = np.arange(1.0, 201.0)[:, None, None] * np.ones((1, 6, 1))
    runs = []
    for _ in range(2):
        latency = CommandLatency(DT, delay=DT, jitter=2 * DT, drop_probability=0.2, seed=11)
        runs.append(np.array([latency(x) for x in inputs]))
    np.testing.assert_array_equal(runs[0], runs[1])  # the same seed replays the same link
    other = CommandLatency(DT, delay=DT, jitter=2 * DT, drop_probability=0.2, seed=12)
    assert not np.array_equal(runs[0], np.array([other(x) for x in inputs]))
    # every output blends commands sent between delay and delay + jitter + a run of drops ago, never newer
    step = np.arange(200)[:, None, None]
    age = step + 1 - runs[0]  # input k + 1 was sent at step k, the held value is the age-weighted blend
    assert (age[5:] >= 1.0 - 1e-12).all()
    assert (np.diff(runs[0], axis=0) >= -1e-12).all()  # stale (older) arrivals are ignored: never goes back


def test_latency_unsent_or_dropped_commands_never_arrive() -> None:
    latency = CommandLatency(DT, delay=0.0)
    assert latency(np.array([[1.0]]), sent=np.array([True]))[0, 0] == 1.0 and latency.arrived.all()
    assert latency(np.array([[5.0]]), sent=np.array([False]))[0, 0] == 1.0  # held, nothing new
    assert not latency.arrived.any()
    lossy = CommandLatency(DT, delay=0.0, drop_probability=0.5, seed=0)
    arrivals = []
    for _ in range(400):
        lossy(np.ones((1, 1)))
        arrivals.append(lossy.arrived[0])
    assert 0.4 < np.mean(arrivals) < 0.6


def test_latency_masked_reset_clears_only_those_rows() -> None:
    latency = CommandLatency(DT, delay=2 * DT)
    first, second = np.ones((3, 2, 5)), 2.0 * np.ones((3, 2, 5))
    latency(first)
    latency(second)
    latency.reset(mask=np.array([False, True, False]))
    out_a, out_b = latency(np.zeros((3, 2, 5))), latency(np.zeros((3, 2, 5)))
    np.testing.assert_array_equal(out_a[[0, 2]], 1.0)
    np.testing.assert_array_equal(out_b[[0, 2]], 2.0)
    np.testing.assert_array_equal(out_a[1], 0.0)
    np.testing.assert_array_equal(out_b[1], 0.0)


def test_latency_per_row_delays_give_the_hand_computed_sequences() -> None:
    """Rows with delays of 1, 1.5 and 2.25 periods, inputs x_n = n + 1: y = x_{n-1}; y = 0.5 x_{n-2} + 0.5 x_{n-1};
    y = 0.25 x_{n-3} + 0.75 x_{n-2} (x_n = 0 before the first command)."""
    latency = CommandLatency(DT, delay=0.0)
    latency.reserve(2.25 * DT)
    latency.reset((3, 1))
    latency.set_rows(np.ones(3, dtype=bool), delay=[DT, 1.5 * DT, 2.25 * DT])
    outputs = np.array([latency(np.full((3, 1), n + 1.0))[:, 0] for n in range(6)])
    expected = np.array([
        [0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
        [0.0, 0.5, 1.5, 2.5, 3.5, 4.5],
        [0.0, 0.0, 0.75, 1.75, 2.75, 3.75],
    ]).T
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(latency.row_parameters["delay"], [DT, 1.5 * DT, 2.25 * DT], atol=1e-15)


def test_latency_per_row_parameters_hold_through_masked_resets_and_a_full_reset_restores_the_configured_ones():
    latency = CommandLatency(DT, delay=DT, drop_probability=0.0, seed=3)
    latency.reset((2, 2, 5))
    latency.set_rows(np.array([False, True]), drop_probability=[0.5])  # both robots of environment 1
    np.testing.assert_array_equal(latency.row_parameters["drop_probability"], [[0.0, 0.0], [0.5, 0.5]])
    latency.reset(mask=np.array([True, True]))
    arrivals = []
    for _ in range(400):
        latency(np.ones((2, 2, 5)))
        arrivals.append(latency.arrived.copy())
    arrivals = np.array(arrivals)
    assert arrivals[1:, 0].all() and 0.4 < arrivals[:, 1].mean() < 0.6  # delay DT: nothing arrives at first
    latency.reset()
    np.testing.assert_array_equal(latency.row_parameters["drop_probability"], 0.0)


def test_latency_per_row_values_are_checked() -> None:
    latency = CommandLatency(DT, delay=DT, jitter=DT)
    latency.reset((2, 5))
    with pytest.raises(ValueError, match="buffer holds"):
        latency.set_rows(np.array([True, False]), delay=[2 * DT])  # 2 + 1 periods: beyond the configured 2
    latency.reserve(3 * DT)
    assert latency.longest == pytest.approx(3 * DT)
    latency.set_rows(np.array([True, False]), delay=[2 * DT])
    with pytest.raises(ValueError, match="drop_probability"):
        latency.set_rows(np.array([True, True]), drop_probability=[0.1, 1.0])
    with pytest.raises(ValueError, match="delay"):
        latency.set_rows(np.array([True, True]), delay=[0.0, -DT])
    with pytest.raises(ValueError, match="one value per selected row"):
        latency.set_rows(np.array([True, True]), jitter=[0.0])
    with pytest.raises(ValueError, match="allocated state"):
        CommandLatency(DT, delay=0.0).set_rows(np.array([True]), delay=[0.0])


def test_lowpass_per_row_time_constants_give_each_row_its_step_response() -> None:
    lowpass = LowPassFilter(DT, time_constant=0.1)
    lowpass.reset((3, 2))
    lowpass.set_rows(np.array([True, False, True]), [0.2, 0.4])
    outputs = np.array([lowpass(np.ones((3, 2))) for _ in range(10)])
    k = np.arange(1, 11)[:, None]
    for row, tau in enumerate((0.2, 0.1, 0.4)):
        np.testing.assert_allclose(outputs[:, row], np.broadcast_to(1.0 - np.exp(-k * DT / tau), (10, 2)), atol=1e-12)
    with pytest.raises(ValueError, match="time_constant"):
        lowpass.set_rows(np.array([True, False, False]), [0.0])


def test_the_chain_names_its_filters() -> None:
    chain = CommandFilterChain.from_config({"dt": DT, "latency": {"delay": DT}, "saturation": {"max_velocity": 1.0}})
    assert isinstance(chain.named("latency"), CommandLatency) and chain.named("lowpass") is None


# ----------------------------------------------------------------------------------------------- watchdog


def test_watchdog_holds_for_the_timeout_then_zero_and_resumes_on_fresh() -> None:
    watchdog = CommandWatchdog(DT, velocity_timeout=0.2)  # holds floor(0.2 / 0.05) = 4 stale steps
    assert watchdog.hold_steps == 4
    command = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(watchdog(command, fresh=True), command)
    garbage = np.array([9.0, 9.0, 9.0])
    held = [watchdog(garbage, fresh=False) for _ in range(4)]
    np.testing.assert_array_equal(held, np.broadcast_to(command, (4, 3)))
    np.testing.assert_array_equal(watchdog(garbage, fresh=False), 0.0)
    np.testing.assert_array_equal(watchdog(garbage, fresh=False), 0.0)
    np.testing.assert_array_equal(watchdog(2.0 * command, fresh=True), 2.0 * command)
    np.testing.assert_array_equal(watchdog(garbage, fresh=False), 2.0 * command)


def test_watchdog_outputs_zero_before_any_fresh_command_and_with_zero_timeout() -> None:
    never_fresh = CommandWatchdog(DT, velocity_timeout=1.0)
    np.testing.assert_array_equal(never_fresh(np.ones((2, 3)), fresh=np.zeros(2, dtype=bool)), 0.0)
    strict = CommandWatchdog(DT, velocity_timeout=0.0)
    np.testing.assert_array_equal(strict(np.ones(3), fresh=True), 1.0)
    np.testing.assert_array_equal(strict(np.ones(3), fresh=False), 0.0)


def test_watchdog_fresh_mask_per_robot_and_per_environment() -> None:
    watchdog = CommandWatchdog(DT, velocity_timeout=0.0)
    command = np.arange(1.0, 13.0).reshape(3, 2, 2)
    per_robot = np.array([[True, False], [False, True], [True, True]])
    watchdog(command, fresh=np.ones((3, 2), dtype=bool))
    output = watchdog(command + 100.0, fresh=per_robot)
    np.testing.assert_array_equal(output[per_robot], (command + 100.0)[per_robot])
    np.testing.assert_array_equal(output[~per_robot], 0.0)
    per_env = watchdog(command, fresh=np.array([False, True, False]))
    np.testing.assert_array_equal(per_env[1], command[1])
    np.testing.assert_array_equal(per_env[[0, 2]], 0.0)


def test_dropped_commands_fire_the_robot_side_watchdog_and_the_robot_stops() -> None:
    """latency -> watchdog: a run of dropped commands longer than velocity_timeout stops the robot."""
    config = {"dt": DT, "latency": {"delay": DT}, "watchdog": {"velocity_timeout": 2 * DT}}
    chain = CommandFilterChain.from_config(config)
    command = np.full((1, 1, 5), 0.1)
    sent = [True] * 3 + [False] * 5 + [True] * 2
    outputs, fired = [], []
    for fresh in sent:
        outputs.append(chain(command, fresh=np.array([[fresh]]))[0, 0, 0])
        fired.append(bool(chain.watchdog_fired[0, 0]))
    # step 0: nothing arrived yet; 1..3: arrivals; 4, 5: held for 2 dt; 6..8: stopped; 9: a command arrived
    np.testing.assert_array_equal(outputs, [0.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.0, 0.0, 0.0, 0.1])
    assert fired == [False] * 6 + [True] * 3 + [False]


# -------------------------------------------------------------------------------------------------- chain

FULL_CONFIG = {
    "dt": DT,
    "saturation": {"max_velocity": [0.22, 0.22, 0.2, 1.2, 1.5]},
    "accel": {"max_accel": [0.5, 0.5, 0.4, 2.0, 3.0], "max_decel": 1.0},
    "lowpass": {"cutoff_hz": 3.0},
    "deadband": {"deadband": 0.01},
    "latency": {"delay": 2 * DT},
    "watchdog": {"velocity_timeout": 0.15},
}


def _run(chain: CommandFilterChain, commands: np.ndarray, fresh: np.ndarray | None = None) -> np.ndarray:
    """Feed a (T, *batch, W) sequence through the chain, one control step at a time."""
    if fresh is None:
        return np.array([chain(command) for command in commands])
    return np.array([chain(command, arrived) for command, arrived in zip(commands, fresh)])


def test_chain_default_order_and_gripper_bypass() -> None:
    chain = CommandFilterChain.from_config(FULL_CONFIG)
    assert chain.order == DEFAULT_ORDER
    commands = np.random.default_rng(1).normal(size=(10, 4, 2, 6))
    outputs = _run(chain, commands)
    np.testing.assert_array_equal(outputs[..., 5], commands[..., 5])
    np.testing.assert_array_equal(outputs[:2, ..., :5], 0.0)  # two steps of latency
    assert not np.allclose(outputs[2:, ..., :5], commands[2:, ..., :5])


def test_chain_follows_the_config_order() -> None:
    config = {"dt": DT, "deadband": {"deadband": 0.3}, "lowpass": {"time_constant": 0.1}}
    commands = np.random.default_rng(2).uniform(-1.0, 1.0, size=(15, 3, 5))
    for order in (["deadband", "lowpass"], ["lowpass", "deadband"]):
        chain = CommandFilterChain.from_config({**config, "order": order})
        assert chain.order == tuple(order)
        parts = {"deadband": Deadband(0.3), "lowpass": LowPassFilter(DT, time_constant=0.1)}
        for command in commands:
            expected = command
            for name in order:
                expected = parts[name](expected)
            np.testing.assert_array_equal(chain(command), expected)
    deadband_first = _run(CommandFilterChain.from_config({**config, "order": ["deadband", "lowpass"]}), commands)
    lowpass_first = _run(CommandFilterChain.from_config({**config, "order": ["lowpass", "deadband"]}), commands)
    assert np.abs(deadband_first - lowpass_first).max() > 0.05


def test_chain_masked_reset_resets_only_those_environments() -> None:
    rng = np.random.default_rng(4)
    commands = rng.normal(size=(30, 4, 2, 6))
    fresh = rng.random(size=(30, 4, 2)) < 0.8
    reference = CommandFilterChain.from_config(FULL_CONFIG)
    reset_chain = CommandFilterChain.from_config(FULL_CONFIG)
    restarted = CommandFilterChain.from_config(FULL_CONFIG)
    mask = np.array([False, True, False, True])
    for t in range(30):
        if t == 12:
            reset_chain.reset(mask=mask)
        out_reference = reference(commands[t], fresh[t])
        out_reset = reset_chain(commands[t], fresh[t])
        np.testing.assert_array_equal(out_reset[~mask], out_reference[~mask])
        if t >= 12:
            out_restarted = restarted(commands[t][mask], fresh[t][mask])
            np.testing.assert_array_equal(out_reset[mask], out_restarted)
            if t < 20:
                assert not np.allclose(out_reset[mask], out_reference[mask])


def test_chain_default_order_output_respects_velocity_and_acceleration_bounds() -> None:
    chain = CommandFilterChain.from_config(FULL_CONFIG)
    rng = np.random.default_rng(5)
    commands = 3.0 * rng.normal(size=(200, 8, 2, 6))
    fresh = rng.random(size=(200, 8, 2)) < 0.7
    outputs = _run(chain, commands, fresh)[..., :5]
    max_velocity = np.array(FULL_CONFIG["saturation"]["max_velocity"])
    assert np.all(np.abs(outputs) <= max_velocity + 1e-12)
    steps = np.diff(np.concatenate([np.zeros((1, 8, 2, 5)), outputs]), axis=0)
    largest_rate = np.maximum(FULL_CONFIG["accel"]["max_accel"], FULL_CONFIG["accel"]["max_decel"])
    # the deadband on the output snaps values below it to zero: a jump of at most the deadband on top
    snap = np.where((outputs == 0.0) | (np.concatenate([np.zeros((1, 8, 2, 5)), outputs[:-1]]) == 0.0), 0.01, 0.0)
    assert np.all(np.abs(steps) <= largest_rate * DT + snap + 1e-12)
    previous = np.concatenate([np.zeros((1, 8, 2, 5)), outputs[:-1]])
    speeding_up = (previous * outputs >= 0.0) & (np.abs(outputs) > np.abs(previous))
    accel_bound = np.broadcast_to(np.array(FULL_CONFIG["accel"]["max_accel"]) * DT, steps.shape)
    assert np.all(np.abs(steps[speeding_up]) <= accel_bound[speeding_up] + snap[speeding_up] + 1e-12)
    assert np.all(np.abs(outputs).max(axis=(0, 1, 2)) > 0.99 * max_velocity)  # the bounds are approached


def test_saturating_before_the_rate_limiter_avoids_windup_dead_time() -> None:
    """Why the default saturates before accel: saturating last would hide the limiter's wound-up state."""
    config = {"dt": DT, "saturation": {"max_velocity": 0.2}, "accel": {"max_accel": 1.0}, "components": [0]}
    commands = np.concatenate([np.full((40, 1), 3.0), np.full((10, 1), -3.0)])
    default = _run(CommandFilterChain.from_config(config), commands)[:, 0]
    saturating_last = _run(CommandFilterChain.from_config({**config, "order": ["accel", "saturation"]}), commands)[:, 0]
    np.testing.assert_allclose(default[39], 0.2)
    np.testing.assert_allclose(default[40:44], [0.15, 0.10, 0.05, 0.0], atol=1e-12)  # reverses at once
    np.testing.assert_allclose(saturating_last[39], 0.2)
    np.testing.assert_allclose(saturating_last[40:44], 0.2)  # state at 2.0 must unwind first: dead time


def test_chain_dt_may_come_from_the_caller() -> None:
    config = {"lowpass": {"time_constant": 0.2}}
    chain = CommandFilterChain.from_config(config, dt=DT)
    assert chain(np.ones(5))[0] == pytest.approx(1.0 - math.exp(-DT / 0.2), abs=1e-15)
    with pytest.raises(ValueError, match="'dt'"):
        CommandFilterChain.from_config({**config, "dt": 0.1}, dt=DT)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"dt": DT, "smoothing": {}}, "unknown command filter config key 'smoothing'"),
        ({"dt": DT, "accel": {"max_accel": -1.0}}, "max_accel must be > 0"),
        ({"dt": DT, "accel": {"max_accel": 1.0, "max_decel": 0.0}}, "max_decel must be > 0"),
        ({"dt": DT, "accel": {"max_acceleration": 1.0}}, "unknown key 'accel.max_acceleration'"),
        ({"dt": DT, "watchdog": {"velocity_timeout": -0.1}}, "velocity_timeout must be a finite number >= 0"),
        ({"dt": DT, "latency": {"delay": -0.1}}, "delay must be a finite number >= 0"),
        ({"dt": DT, "latency": {"latency_steps": 2}}, "unknown key 'latency.latency_steps'"),
        ({"dt": DT, "latency": {"delay": 0.1, "drop_probability": 1.0}}, "drop_probability must be in"),
        ({"dt": DT, "latency": {"delay": 0.1, "seed": -1}}, "seed must be a non-negative int"),
        ({"latency": {"delay": 0.1}}, "needs the control period 'dt'"),
        ({"deadband": {"deadband": 0.1}, "feedback": "odometry"}, "'feedback' must be one of open_loop"),
        ({"saturation": {"max_velocity": 1.0, "scale_velocities": [[0, 7]]}}, "scale_velocities names a component"),
        ({"saturation": {"max_velocity": 1.0, "scale_velocities": [[0, 1], [1]]}}, "more than one group"),
        ({"deadband": {"deadband": 0.1}, "order": ["deadband", "kalman"]}, "unknown filter 'kalman'"),
        ({"deadband": {"deadband": 0.1}, "order": ["latency"]}, "no 'latency' section"),
        ({"dt": DT, "deadband": {"deadband": 0.1}, "latency": {"delay": 0.1}, "order": ["latency"]},
         "'deadband' is configured but not listed in 'order'"),
        ({"deadband": {"deadband": 0.1}, "order": ["deadband", "deadband"]}, "more than once"),
        ({"dt": DT, "deadband": {"deadband": 0.1}, "watchdog": {"velocity_timeout": 0.1},
          "order": ["deadband", "watchdog"]}, "watchdog must be the first filter or come right after the latency"),
        ({"lowpass": {"time_constant": 0.1}}, "needs the control period 'dt'"),
        ({"dt": DT, "lowpass": {"time_constant": 0.1, "cutoff_hz": 2.0}}, "exactly one of time_constant"),
        ({"dt": -DT}, "'dt' must be a finite number > 0"),
        ({"saturation": {"max_velocity": [0.2, 0.2]}}, "max_velocity has 2 values but the commands have 5"),
        ({"saturation": {"max_velocity": 0.2, "min_velocity": 0.1}}, "min_velocity must be <= 0"),
        ({"saturation": {}}, "needs 'saturation.max_velocity'"),
        ({"deadband": {"deadband": -0.1}}, "deadband must be >= 0"),
        ({"deadband": {"deadband": 0.1}, "components": [0, 0]}, "'components' must not repeat"),
    ],
)
def test_chain_refuses_bad_configs_naming_the_key(config: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        CommandFilterChain.from_config(config)


def test_chain_refuses_non_finite_commands_and_shape_changes() -> None:
    chain = CommandFilterChain.from_config(FULL_CONFIG)
    chain.reset((4, 2, 6))
    bad = np.zeros((4, 2, 6))
    bad[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match="1 non-finite"):
        chain(bad)
    with pytest.raises(ValueError, match=r"shape \(4, 2, 6\)"):
        chain(np.zeros((3, 2, 6)))
    with pytest.raises(ValueError, match="components"):
        chain.reset((4, 2, 3))
    with pytest.raises(ValueError, match="mask has shape"):
        chain.reset(mask=np.ones(3, dtype=bool))


# ------------------------------------------------------------------------------ nav2 order and semantics


def test_deadband_on_the_output_leaves_no_creep_velocity_in_the_low_pass_tail() -> None:
    """Default order: the deadband comes after the low-pass, so its decaying tail snaps to zero."""
    config = {"dt": DT, "lowpass": {"time_constant": 0.1}, "deadband": {"deadband": 0.02}, "components": [0]}
    commands = np.concatenate([np.full((20, 1), 0.2), np.zeros((40, 1))])
    outputs = _run(CommandFilterChain.from_config(config), commands)[:, 0]
    # hand-computed: the low-pass state decays as y_20 exp(-k dt / tau) after the command drops to zero
    alpha = 1.0 - math.exp(-DT / 0.1)
    state = 0.2 * (1.0 - (1.0 - alpha) ** 20) * (1.0 - alpha) ** np.arange(1, 41)
    np.testing.assert_allclose(outputs[20:], np.where(state < 0.02, 0.0, state), rtol=0, atol=1e-15)
    assert outputs[-1] == 0.0 and np.count_nonzero(outputs[20:]) == np.count_nonzero(state >= 0.02)
    before = _run(CommandFilterChain.from_config({**config, "order": ["deadband", "lowpass"]}), commands)[:, 0]
    assert 0.0 < before[-1] < 0.02  # deadband first: the tail creeps on


def test_scale_velocities_keeps_the_direction_when_one_axis_saturates() -> None:
    command = np.array([[0.4, 0.1]])  # vx saturates at 0.2: per axis gives (0.2, 0.1), scaled (0.2, 0.05)
    per_axis = VelocitySaturation(max_velocity=0.2)(command)
    scaled = VelocitySaturation(max_velocity=0.2, scale_velocities=True)(command)
    np.testing.assert_allclose(per_axis, [[0.2, 0.1]])
    np.testing.assert_allclose(scaled, [[0.2, 0.05]])
    grouped = VelocitySaturation(max_velocity=0.2, scale_velocities=[[0, 1], [2]])(np.array([[0.4, 0.1, 0.1]]))
    np.testing.assert_allclose(grouped, [[0.2, 0.05, 0.1]])  # the other group is left alone


def test_scale_velocities_in_the_accel_limiter_keeps_the_direction_of_the_change() -> None:
    """From rest towards (0.2, 0.1) with a dt = 0.025 on both axes: nav2's eta = 0.025 / 0.2 scales both."""
    limiter = AccelerationLimiter(DT, max_accel=0.5, scale_velocities=True)
    target = np.array([[0.2, 0.1]])
    outputs = np.array([limiter(target)[0] for _ in range(10)])
    np.testing.assert_allclose(outputs[:8], np.outer(np.arange(1, 9) * 0.125, [0.2, 0.1]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(outputs[8:], [[0.2, 0.1]] * 2, rtol=0, atol=1e-15)
    assert np.all(np.abs(np.diff(np.vstack([[0.0, 0.0], outputs]), axis=0)) <= 0.5 * DT + 1e-15)
    per_axis = AccelerationLimiter(DT, max_accel=0.5)
    first = per_axis(target)[0]
    np.testing.assert_allclose(first, [0.025, 0.025])  # per axis: the direction bends to 45 degrees


def test_closed_loop_feedback_limits_relative_to_the_applied_command() -> None:
    """Closed loop: the limiter starts from what the robot applied, not from its own last output."""
    config = {"dt": DT, "accel": {"max_accel": 1.0}, "components": [0]}
    open_loop = CommandFilterChain.from_config(config)
    closed_loop = CommandFilterChain.from_config({**config, "feedback": "closed_loop"})
    target = np.array([[1.0]])
    applied = np.array([[0.0]])
    for step in range(1, 5):
        assert open_loop(target, applied=applied)[0, 0] == pytest.approx(0.05 * step)  # ignores applied
        # the robot (e.g. the safety filter) held it at 0.0: each step starts again from zero
        assert closed_loop(target, applied=applied)[0, 0] == pytest.approx(0.05)
    assert closed_loop(target, applied=np.array([[0.5]]))[0, 0] == pytest.approx(0.55)
    with pytest.raises(ValueError, match="closed-loop feedback needs"):
        closed_loop(target, applied=np.zeros((2, 1)))
    with pytest.raises(ValueError, match="closed-loop feedback needs applied="):
        closed_loop(target)


def test_scale_velocities_on_random_commands_keeps_every_limit_and_every_direction() -> None:
    rng = np.random.default_rng(8)
    max_velocity = np.array([0.22, 0.22, 0.2, 1.2, 1.5])
    saturation = VelocitySaturation(max_velocity, scale_velocities=[[0, 1], [2, 3, 4]])
    limiter = AccelerationLimiter(DT, max_accel=[0.5, 0.5, 0.4, 2.5, 3.0], max_decel=1.0, scale_velocities=True)
    previous = np.zeros((16, 5))
    for command in 0.5 * rng.normal(size=(100, 16, 5)) * max_velocity * 3:
        saturated = saturation(command)
        assert np.all(np.abs(saturated) <= max_velocity + 1e-12)
        for group in ([0, 1], [2, 3, 4]):  # each group is a non-negative multiple of the command
            ratio = np.linalg.norm(saturated[:, group], axis=1) / np.linalg.norm(command[:, group], axis=1)
            np.testing.assert_allclose(saturated[:, group], ratio[:, None] * command[:, group], atol=1e-12)
        output = limiter(saturated)
        change, wanted = output - previous, saturated - previous
        eta = np.linalg.norm(change, axis=1) / np.linalg.norm(wanted, axis=1)
        np.testing.assert_allclose(change, eta[:, None] * wanted, atol=1e-12)  # one factor for the whole change
        assert np.all(np.abs(change) <= np.maximum([0.5, 0.5, 0.4, 2.5, 3.0], 1.0) * DT + 1e-12)
        previous = output
