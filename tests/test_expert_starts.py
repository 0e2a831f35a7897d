"""Episode snapshots and expert start states: a restored episode continues exactly as the original did."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import drive_oracle

from controllers.adaptive import AdaptiveController
from controllers.oracle import OracleController
from hybrid_transport.task.env import TransportEnv
from learning.dereco.expert_starts import record_expert_starts
from learning.runs.training_log import RolloutMonitor


def test_restored_snapshot_continues_the_episode_identically(scenario):
    with TransportEnv(scenario, num_envs=2) as original, TransportEnv(scenario, num_envs=2) as restored:
        for _ in drive_oracle(original, 60):  # into the grasp: the object is held, the fingers feel forces
            pass
        snapshot = original.snapshot(1)
        assert snapshot.steps == 60
        restored.set_start_states([snapshot], 1.0)
        restored.reset(seed=99)  # any seed: with fraction 1 every episode starts from the snapshot
        rng = np.random.default_rng(0)
        for _ in range(10):
            actions = rng.uniform(-1.0, 1.0, (2, 2, 6))
            expected = original.step(actions)
            got = restored.step(np.stack([actions[1], actions[1]]))
            np.testing.assert_array_equal(got.obs[0], expected.obs[1])
            np.testing.assert_array_equal(got.reward[0], expected.reward[1])
        assert restored._steps[0] == original._steps[1] == 70


def test_restored_episode_keeps_its_time_limit_and_history(scenario):
    with TransportEnv(scenario, num_envs=1) as env:
        for _ in drive_oracle(env, env.episode_steps - 3):
            pass
        snapshot = env.snapshot(0)
        assert snapshot.lifted  # the oracle has lifted the object by now
        env.set_start_states([snapshot], 1.0)
        env.reset(seed=1)
        dones = [env.step(np.zeros((1, 2, 6))).done[0] for _ in range(3)]
        assert dones == [False, False, True]


def test_start_states_refuse_bad_input(scenario):
    with TransportEnv(scenario, num_envs=1) as env:
        env.reset(seed=0)
        snapshot = env.snapshot(0)
        with pytest.raises(ValueError, match="fraction"):
            env.set_start_states([snapshot], 1.5)
        with pytest.raises(ValueError, match="at least one snapshot"):
            env.set_start_states([], 0.5)
        with pytest.raises(ValueError, match="environment index"):
            env.snapshot(3)


def test_recorded_starts_come_from_successful_episodes_and_are_left_out_of_the_success_rate(scenario):
    snapshots, stats = record_expert_starts(scenario, OracleController(scenario.sim.control_period), 4, seed=8,
                                            every=20, num_envs=4)
    assert stats["episodes"] == 4 and stats["success"] == 1.0  # the oracle solves the seen objects
    assert len(snapshots) == stats["snapshots"] == 4 * (scenario.episode_steps // 20 - 1)
    assert all(s.steps % 20 == 0 and 0 < s.steps < scenario.episode_steps for s in snapshots)

    monitor = RolloutMonitor(TransportEnv(scenario, num_envs=2))
    try:
        monitor.env.set_start_states(snapshots[-2:], 1.0)  # both near the end of their episodes
        monitor.reset(seed=0)
        for _ in range(30):
            monitor.step(np.zeros((2, 2, 6)))
        stats = monitor.pop()
    finally:
        monitor.close()
    assert stats["episodes"] == 0 and np.isnan(stats["success"])
    assert stats["snapshot_episodes"] >= 2


def test_the_adaptive_controller_records_start_states_driven_as_evaluation_drives_it(scenario):
    # the blind adaptive controller declares the probe events and the applied command: recorded through
    # controller_commands it succeeds on the seen objects as it does in evaluation, and its states are kept
    snapshots, stats = record_expert_starts(scenario, AdaptiveController(scenario.sim.control_period), 4, seed=8,
                                            every=20, num_envs=4)
    assert stats["success"] >= 0.75
    assert len(snapshots) == stats["snapshots"] == round(4 * stats["success"]) * (scenario.episode_steps // 20 - 1)


def test_a_snapshot_records_whether_a_hand_had_probed_the_object_and_a_restored_episode_keeps_it(scenario):
    with TransportEnv(scenario, num_envs=2) as env:
        probed_so_far = np.zeros(2, dtype=bool)
        snapshots = []
        for step, out in drive_oracle(env, 60):  # from the home pose into the grasp
            probed_so_far |= out.info["hand_probes_object"].any(axis=1)
            np.testing.assert_array_equal(env.episode_probed, probed_so_far)
            if step in (5, 60):
                snapshots.append(env.snapshot(0))
        assert [s.probed for s in snapshots] == [False, True]  # at home nothing probed; in the grasp it has
        for snapshot in snapshots:
            env.set_start_states([snapshot], 1.0)
            env.reset(seed=1)
            np.testing.assert_array_equal(env.episode_probed, [snapshot.probed] * 2)
        env.set_start_states((), 0.0)
        env.reset(seed=1)
        assert not env.episode_probed.any()  # a fresh episode has probed nothing


def test_after_probe_starts_are_the_steps_that_follow_each_episodes_first_probe(scenario):
    snapshots, stats = record_expert_starts(scenario, AdaptiveController(scenario.sim.control_period), 4, seed=8,
                                            after_probe_steps=5, num_envs=4)
    successes = round(4 * stats["success"])
    assert successes >= 3 and len(snapshots) == stats["snapshots"] == 5 * successes
    assert all(s.probed for s in snapshots)  # each taken once a hand had probed: a teacher starts there with p
    for start in range(0, len(snapshots), 5):  # five consecutive control steps of one episode each
        steps = [s.steps for s in snapshots[start : start + 5]]
        assert steps == list(range(steps[0], steps[0] + 5)) and steps[0] > 1
    with pytest.raises(ValueError, match="after_probe_steps"):
        record_expert_starts(scenario, AdaptiveController(scenario.sim.control_period), 4, seed=8,
                             after_probe_steps=-1)
