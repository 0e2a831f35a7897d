"""Servo gain and joint damping variation: written into each episode's model, within the ranges, seeded, apart from
the episodes' draws, and off by default."""

from __future__ import annotations

import dataclasses

import numpy as np

from hybrid_transport.task.env import TransportEnv

RANGES = {"servo_kp": (0.5, 2.0), "servo_kv": (0.8, 1.2), "joint_damping": (0.25, 4.0)}


def _varied(scenario, **ranges):
    return scenario.replace(randomization=dataclasses.replace(scenario.randomization, **(ranges or RANGES)))


def _factors(env: TransportEnv, k: int) -> dict[str, np.ndarray]:
    """Env k's servo gains and joint damping over the scene's nominal ones, read from its MuJoCo model."""
    nominal, model = env.scene.model, env.models[k]
    actuators = np.stack([robot.velocity_actuators for robot in env.scene.robots])
    dofs = np.stack([robot.dof_adr for robot in env.scene.robots])
    assert np.array_equal(model.actuator_biasprm[actuators, 1], -model.actuator_gainprm[actuators, 0])
    return {
        "servo_kp": model.actuator_gainprm[actuators, 0] / nominal.actuator_gainprm[actuators, 0],
        "servo_kv": model.actuator_biasprm[actuators, 2] / nominal.actuator_biasprm[actuators, 2],
        "joint_damping": model.dof_damping[dofs] / nominal.dof_damping[dofs],
    }


def test_each_episode_writes_its_own_factors_per_servo_and_joint_within_the_ranges(scenario):
    with TransportEnv(_varied(scenario), num_envs=3) as env:
        env.reset(seed=0)
        first = [_factors(env, k) for k in range(3)]
        for k in range(3):
            for name, (low, high) in RANGES.items():
                assert np.all((first[k][name] >= low) & (first[k][name] <= high)), name
                assert len(np.unique(first[k][name])) == first[k][name].size  # each servo / joint its own draw
            grippers = [robot.gripper_actuator for robot in env.scene.robots]
            nominal = env.scene.model.actuator_gainprm[grippers]
            np.testing.assert_array_equal(env.models[k].actuator_gainprm[grippers], nominal)
        assert not np.array_equal(first[0]["servo_kp"], first[1]["servo_kp"])
        env.reset()  # the next episodes draw again
        assert not np.array_equal(_factors(env, 0)["servo_kp"], first[0]["servo_kp"])


def test_the_same_seed_gives_the_same_gains_and_the_episodes_stay_those_of_the_unvaried_scenario(scenario):
    def gains(current, seed):
        with TransportEnv(current, num_envs=2) as env:
            env.reset(seed=seed)
            return [_factors(env, k) for k in range(2)], list(env.episode_params)

    varied, episodes = gains(_varied(scenario), 4)
    again, _ = gains(_varied(scenario), 4)
    other, _ = gains(_varied(scenario), 5)
    for k in range(2):
        for name in RANGES:
            np.testing.assert_array_equal(again[k][name], varied[k][name])
        assert not np.array_equal(other[k]["servo_kp"], varied[k]["servo_kp"])
    assert gains(scenario, 4)[1] == episodes  # objects, masses, frictions and tables are drawn as without it


def test_the_varied_gains_change_how_the_servos_track(scenario):
    """The same commands move a robot with weaker servos and more damping differently."""
    actions = np.zeros((1, 2, 6))
    actions[0, :, 3] = 1.0  # arm_flex at full speed
    positions = []
    for current in (scenario, _varied(scenario, servo_kp=(0.25, 0.25), joint_damping=(4.0, 4.0))):
        with TransportEnv(current, num_envs=1, safety_filter=False) as env:
            env.reset(seed=0)
            for _ in range(5):
                env.step(actions)
            positions.append(env._robot_q()[0, :, 4].copy())
    assert np.all(np.abs(positions[1] - positions[0]) > 1e-3)


def test_no_variation_by_default(scenario):
    with TransportEnv(scenario, num_envs=2) as env:
        env.reset(seed=0)
        assert env.servo_variation is None
        for k in range(2):
            for factors in _factors(env, k).values():
                np.testing.assert_array_equal(factors, 1.0)
