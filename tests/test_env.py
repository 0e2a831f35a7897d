"""The batched transport environment: observations, force signals, determinism, isolation of bad envs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hybrid_transport.config.scenario import ObservationSection, load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.observations import OBS_SLICES

STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _mujoco_data(env: TransportEnv, k: int, measured: bool = False) -> mujoco.MjData:
    """An independent MjData holding env k's current (or measured) physics state, kinematics computed."""
    data = mujoco.MjData(env.models[k])
    mujoco.mj_setState(env.models[k], data, (env._measured if measured else env._state)[k], STATE)
    mujoco.mj_forward(env.models[k], data)
    return data


def _quat_of(matrix: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, matrix.ravel())
    return quat


def _rotation_angle_between(q1: np.ndarray, q2: np.ndarray) -> float:
    return 2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))


def test_observation_slices_match_mujoco_state(scenario):
    env = TransportEnv(scenario, num_envs=3)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(8):
        out = env.step(rng.uniform(-1, 1, (3, 2, 6)))
    for k in range(3):
        data = _mujoco_data(env, k, measured=True)
        obj_pos, obj_rot = data.xpos[env.scene.object_body], data.xmat[env.scene.object_body].reshape(3, 3)
        for r, robot in enumerate(env.scene.robots):
            o = out.obs[k, r].astype(float)
            np.testing.assert_allclose(o[OBS_SLICES["arm_joints"]], data.qpos[robot.qpos_adr[3:6]], atol=1e-6)
            fingers = data.qpos[robot.qpos_adr[6:8]] < scenario.observation.finger_closed_below
            np.testing.assert_array_equal(o[OBS_SLICES["fingers_closed"]], fingers.astype(float))
            ee_pos = data.site_xpos[robot.ee_site]
            ee_rot = data.site_xmat[robot.ee_site].reshape(3, 3)
            np.testing.assert_allclose(o[OBS_SLICES["object_pos_in_ee"]], ee_rot.T @ (obj_pos - ee_pos), atol=1e-5)
            # Orientation: the object frame turned by the robot's placement yaw, relative to the ee frame.
            yaw = robot.base_yaw
            turn = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
            expected = _quat_of(ee_rot.T @ obj_rot @ turn)
            got = o[OBS_SLICES["object_quat_in_ee"]]
            assert np.linalg.norm(got) == pytest.approx(1.0, abs=1e-5)
            assert _rotation_angle_between(got, expected) < 1e-3
            base_yaw = yaw + data.qpos[robot.qpos_adr[2]]
            c, s = np.cos(base_yaw), np.sin(base_yaw)
            goal = np.array(scenario.task.goal) - obj_pos
            np.testing.assert_allclose(
                o[OBS_SLICES["goal_vector"]],
                [c * goal[0] + s * goal[1], -s * goal[0] + c * goal[1], goal[2]],
                atol=1e-5,
            )
    # The critic input is (o_i, o_j, p_i) for each agent.
    np.testing.assert_array_equal(out.critic_obs[:, 0, :27], out.obs[:, 0])
    np.testing.assert_array_equal(out.critic_obs[:, 0, 27:54], out.obs[:, 1])
    np.testing.assert_array_equal(out.critic_obs[:, 1, 27:54], out.obs[:, 0])
    np.testing.assert_array_equal(out.critic_obs[:, :, 54:], out.priv)
    env.close()


def test_previous_action_is_observed(scenario):
    env = TransportEnv(scenario, num_envs=2)
    env.reset(seed=0)
    action = np.random.default_rng(1).uniform(-1, 1, (2, 2, 6))
    out = env.step(action)
    np.testing.assert_allclose(out.obs[..., OBS_SLICES["prev_action"]], action, atol=1e-6)
    env.close()


def test_privileged_information(scenario):
    env = TransportEnv(scenario, num_envs=4)
    out = env.reset(seed=5)
    assert out.priv.shape == (4, 2, env.priv_dim)
    for k, params in enumerate(env.episode_params):
        for i in range(2):
            one_hot = out.priv[k, i, :3]
            assert one_hot.sum() == 1
            assert scenario.objects.one_hot_shapes[int(one_hot.argmax())] == params.object_name
            assert out.priv[k, i, 3] == pytest.approx(params.mass, rel=1e-6)
            assert out.priv[k, i, 4] == pytest.approx(params.friction, rel=1e-6)
        assert env.models[k].body_mass[env.scene.object_body] == pytest.approx(params.mass)
    env.close()


def test_one_hot_privileged_information_is_the_episode_vector_for_both_robots_and_ends_their_critic_input(scenario):
    """Both robots' rows of ``priv`` hold the vector the environment gave each episode before p was per robot
    (shape one-hot, mass, friction, bounding-box extents, float32), at the reset and after steps that reset some
    episodes; agent i's critic input ends with its own p_i."""
    short = scenario.replace(task=scenario.task.__class__(episode_seconds=0.2))  # 4 steps per episode
    env = TransportEnv(short, num_envs=3)
    outputs = [env.reset(seed=4)]
    params_seen = [list(env.episode_params)]
    rng = np.random.default_rng(3)
    for _ in range(5):
        outputs.append(env.step(rng.uniform(-1, 1, (3, 2, 6))))
        params_seen.append(list(env.episode_params))
    assert outputs[4].done.all()  # the outputs from the fourth step on are the next episodes'
    for out, episode_params in zip(outputs, params_seen):
        assert out.priv.shape == (3, 2, env.priv_dim) and out.priv.dtype == np.float32
        for k, params in enumerate(episode_params):
            one_hot = [name == params.object_name for name in env.one_hot_shapes]
            extents = env.scene.shapes[params.object_name].spec.extents()
            expected = np.concatenate([one_hot, [params.mass, params.friction], extents]).astype(np.float32)
            np.testing.assert_array_equal(out.priv[k, 0], expected)
            np.testing.assert_array_equal(out.priv[k, 1], expected)
        for i in range(2):
            np.testing.assert_array_equal(out.critic_obs[:, i, 2 * env.obs_dim :], out.priv[:, i])
    env.close()


def test_press_and_release_gives_plus_then_minus_one(scenario):
    """Close robot 0's gripper on the object, then open it: +1 then -1 on the left pad's y axis."""
    env = TransportEnv(scenario, num_envs=1)
    env.reset(seed=0)
    data = _mujoco_data(env, 0)
    robot = env.scene.robots[0]
    # Put the object's grasp point into robot 0's open gripper (object level, long axis along x).
    grasp = env.scene.shapes[env.episode_params[0].object_name].spec.grasp_points[0]
    adr = env.scene.object_qpos_adr
    data.qpos[adr : adr + 3] = data.site_xpos[robot.ee_site] - grasp
    data.qvel[:] = 0
    mujoco.mj_getState(env.models[0], data, env._state[0], STATE)
    env._prev_force[:] = 0.0  # the sensors read zero before the squeeze
    squeeze = np.zeros((1, 2, 6))
    squeeze[0, 0, 5] = 1.0
    left_y = OBS_SLICES["force_ternary"].start + 1
    right_y = left_y + 3
    out = env.step(squeeze)
    assert out.obs[0, 0, left_y] == 1.0 and out.obs[0, 0, right_y] == -1.0
    for _ in range(3):
        out = env.step(squeeze)
    assert out.obs[0, 0, left_y] == 0.0  # a steady grip reads no change
    release = squeeze.copy()
    release[0, 0, 5] = -1.0
    out = env.step(release)
    assert out.obs[0, 0, left_y] == -1.0 and out.obs[0, 0, right_y] == 1.0
    env.close()


def _run(scenario, actions: np.ndarray, seed: int):
    env = TransportEnv(scenario, num_envs=actions.shape[1])
    out = env.reset(seed=seed)
    observations, rewards, infos = [out.obs], [], []
    for step in actions:
        out = env.step(step)
        observations.append(out.obs)
        rewards.append(out.reward)
        infos.append(out.info)
    env.close()
    return np.array(observations), np.array(rewards), infos


def test_same_seed_gives_bit_identical_rollouts(scenario):
    actions = np.random.default_rng(2).uniform(-1, 1, (25, 3, 2, 6))
    obs_a, rew_a, _ = _run(scenario, actions, seed=11)
    obs_b, rew_b, _ = _run(scenario, actions, seed=11)
    assert np.array_equal(obs_a, obs_b) and np.array_equal(rew_a, rew_b)
    obs_c, _, _ = _run(scenario, actions, seed=12)
    assert not np.array_equal(obs_a, obs_c)


def test_nan_action_in_one_env_is_a_safe_stop_and_leaves_the_others_alone(scenario):
    actions = np.random.default_rng(3).uniform(-1, 1, (10, 3, 2, 6))
    poisoned = actions.copy()
    poisoned[4:, 1, 0, 2] = np.nan
    obs_a, rew_a, _ = _run(scenario, actions, seed=4)
    obs_b, rew_b, infos = _run(scenario, poisoned, seed=4)
    others = [0, 2]
    assert np.array_equal(obs_a[:, others], obs_b[:, others])
    assert np.array_equal(rew_a[:, others], rew_b[:, others])
    assert all(info["invalid_actions"][1] for info in infos[4:])
    assert not any(info["invalid_actions"][others].any() for info in infos)
    assert np.isfinite(obs_b).all()


def test_diverging_env_ends_with_a_flag_and_the_rest_continue(scenario):
    env = TransportEnv(scenario, num_envs=3)
    env.reset(seed=8)
    zero = np.zeros((3, 2, 6))
    env.step(zero)
    reference = env._state[[0, 2]].copy()
    env._state[1, env._qvel_offset] = np.nan  # poison env 1's physics
    out = env.step(zero)
    assert out.info["diverged"].tolist() == [False, True, False]
    assert out.done.tolist() == [False, True, False] and not out.truncated.any()
    assert np.isfinite(out.obs).all()
    # The healthy environments stepped on as if nothing happened.
    healthy = TransportEnv(scenario, num_envs=3)
    healthy.reset(seed=8)
    healthy.step(zero)
    healthy.step(zero)
    np.testing.assert_array_equal(env._state[[0, 2]], healthy._state[[0, 2]])
    assert not np.array_equal(reference, env._state[[0, 2]])
    env.close()
    healthy.close()


def test_time_limit_truncates_and_resets(scenario):
    short = scenario.replace(task=scenario.task.__class__(episode_seconds=0.2))
    env = TransportEnv(short, num_envs=2)
    env.reset(seed=0)
    outs = [env.step(np.zeros((2, 2, 6))) for _ in range(4)]
    assert [o.done.all() for o in outs] == [False, False, False, True]
    assert outs[-1].truncated.all()
    assert outs[-1].info["final_critic_obs"].shape == (2, 2, 2 * 27 + env.priv_dim)
    assert (outs[-1].info["outcome"] == 1).all()  # never lifted: a grasp-and-lift failure
    env.close()


def test_wrong_action_shape_is_refused(scenario):
    env = TransportEnv(scenario, num_envs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(num_envs, 2, 6\)"):
        env.step(np.zeros((2, 6)))
    env.close()


def test_command_filters_run_before_the_safety_filter(scenario):
    """controller -> command filters -> safety-filter QP -> actuators.

    A one-step latency in the chain delays the lift command by one step; near the top of the lift's
    range the QP, which comes after the chain, still brakes the delayed command at the limit.
    """
    import dataclasses

    chain = {
        "latency": {"delay": scenario.sim.control_period},
        "saturation": {"max_velocity": [0.22, 0.22, 0.1, 1.2, 1.5]},
    }
    filtered = scenario.replace(
        command_filters=dataclasses.replace(scenario.command_filters, enabled=True, chain=chain)
    )
    env = TransportEnv(filtered, num_envs=1)
    env.reset(seed=0)
    lift = env._velocity_actuators[0][3]
    up = np.zeros((1, 2, 6))
    up[0, :, 2] = 1.0  # full-speed lift: 0.2 m/s, saturated to 0.1 by the chain
    env.step(up)
    assert env._ctrl[0, lift] == 0.0  # the latency holds it back one step
    accel_step = env.safety.config.max_acceleration[2] * env.control_period
    commands = []
    margin = filtered.safety_filter.position_margin
    top = env.robot_model.q_upper[3] - margin
    for _ in range(80):
        q_lift = env._robot_q()[0, 0, 3]
        env.step(up)
        commands.append(env._ctrl[0, lift])
        # The QP brakes what reaches the actuator, whatever the chain sent: at the margin-shrunk limit
        # it commands no further rise, and the joint never passes its real limit.
        if q_lift >= top:
            assert env._ctrl[0, lift] <= 1e-9
        assert env._robot_q()[0, 0, 3] <= env.robot_model.q_upper[3]
    commands = np.array(commands)
    assert commands[0] == pytest.approx(accel_step)  # the QP ramps the chain's output at its acceleration limit
    assert commands.max() == pytest.approx(0.1)  # and never exceeds the chain's saturation
    assert np.all(np.diff(commands) <= accel_step + 1e-9)
    assert env._robot_q()[0, 0, 3] > top - 0.01  # the lift got to its margin-shrunk limit and stopped
    env.close()


def test_fingers_read_closed_on_every_catalog_object_held_and_open_at_home(catalog):
    """The observation's finger bits, from the finger joints while each object is squeezed and after opening."""
    from hybrid_transport.sim.analytic_grasp import drive, grasp_and_lift
    from hybrid_transport.sim.scene import HOME_QPOS, EpisodeParams, SceneConfig, build_scene

    threshold = ObservationSection().finger_closed_below
    assert HOME_QPOS[6] > threshold
    scene = build_scene(SceneConfig(objects=tuple(catalog)), catalog)
    for name in catalog:
        model = scene.make_model()
        data = mujoco.MjData(model)
        scene.apply_episode(model, data, EpisodeParams(name, mass=0.5, friction=0.8, table_height=0.45))
        grasp_and_lift(scene, model, data, name, grip=0.75, lift_height=0.05)
        for robot in scene.robots:
            fingers = data.qpos[robot.qpos_adr[6:8]]
            assert np.all(fingers < threshold), f"{name}: fingers at {fingers} read open while holding it"
        hold = [data.act[model.actuator_actadr[r.velocity_actuators]].copy() for r in scene.robots]
        drive(scene, model, data, hold, grip=-1.0, seconds=1.0)
        assert np.all(data.qpos[scene.robots[0].qpos_adr[6:8]] > threshold), f"{name}: open fingers read closed"


def test_closed_loop_command_filters_start_from_the_command_the_safety_filter_applied(scenario):
    """At the top of the lift the QP holds the joint (applied 0) while the chain still asks to rise.

    Commanded down again, the closed-loop chain ramps down from the applied 0 at once; the open-loop
    chain first has to decelerate its own wound-up output, so the robot keeps still meanwhile.
    """
    import dataclasses

    dt = scenario.sim.control_period
    first_down = {}
    for feedback in ("open_loop", "closed_loop"):
        chain = {"feedback": feedback, "saturation": {"max_velocity": [0.22, 0.22, 0.1, 1.2, 1.5]},
                 "accel": {"max_accel": 0.2}}
        section = dataclasses.replace(scenario.command_filters, enabled=True, chain=chain)
        env = TransportEnv(scenario.replace(command_filters=section), num_envs=1)
        env.reset(seed=0)
        up = np.zeros((1, 2, 6))
        up[0, :, 2] = 1.0
        for _ in range(120):
            out = env.step(up)
        assert out.info["applied_command"][0, 0, 2] == pytest.approx(0.0, abs=1e-9)  # held at the limit
        first_down[feedback] = [env.step(-up).info["applied_command"][0, 0, 2] for _ in range(3)]
        env.close()
    np.testing.assert_allclose(first_down["closed_loop"], [-0.2 * dt, -0.4 * dt, -0.6 * dt], atol=1e-9)
    assert all(v >= -1e-9 for v in first_down["open_loop"])


#: what the environment returned on the paper scenarios before the sensor models existed (issue 14):
#: regenerate with ``python tests/test_env.py`` only when a change of behaviour is intended
RECORDED_ROLLOUTS = Path(__file__).parent / "data" / "paper_scenario_rollouts.npz"
RECORDED_SCENARIOS = ("train.toml", "quickstart.toml")


def record_rollouts(steps: int = 100) -> dict[str, np.ndarray]:
    """Observations, rewards and goal distances of the scripted controller, 2 environments, seed 11, on each
    of RECORDED_SCENARIOS as shipped (no sensor models, no servo variation; quickstart has command filters)."""
    from controllers.registry import controller_factory

    arrays = {}
    for name in RECORDED_SCENARIOS:
        shipped = load_scenario(scenarios_dir() / name)
        shipped = shipped.replace(sim=dataclasses.replace(shipped.sim, num_envs=2, threads=1))
        controller = controller_factory("scripted", shipped, {})()
        with TransportEnv(shipped) as env:
            out = env.reset(seed=11)
            controller.reset(2)
            obs, rewards, distances = [out.obs], [], []
            for _ in range(steps):
                out = env.step(controller.act(out.obs))
                obs.append(out.obs)
                rewards.append(out.reward)
                distances.append(out.info["goal_distance"])
        key = name.removesuffix(".toml")
        arrays[f"{key}/obs"] = np.array(obs)
        arrays[f"{key}/reward"] = np.array(rewards)
        arrays[f"{key}/goal_distance"] = np.array(distances)
    return arrays


def test_paper_scenarios_without_sensor_settings_reproduce_the_recorded_rollouts():
    """Sensor models and servo variation are off when a scenario does not set them: the shipped scenarios give
    the observations, rewards and errors recorded before those models existed, the discrete signals (ternary
    force, finger bits) exactly and the rest to float32 rounding."""
    recorded = np.load(RECORDED_ROLLOUTS)
    current = record_rollouts()
    assert sorted(recorded.files) == sorted(current)
    discrete = np.r_[OBS_SLICES["fingers_closed"], OBS_SLICES["force_ternary"]]
    for key, value in current.items():
        if key.endswith("/obs"):
            np.testing.assert_array_equal(value[..., discrete], recorded[key][..., discrete], err_msg=key)
        np.testing.assert_allclose(value, recorded[key], rtol=0.0, atol=1e-6, err_msg=key)


if __name__ == "__main__":
    np.savez_compressed(RECORDED_ROLLOUTS, **record_rollouts())
    print(f"wrote {RECORDED_ROLLOUTS}")
