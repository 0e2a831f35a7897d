"""The PettingZoo and Gymnasium adapters pass the libraries' own checks and translate TransportEnv faithfully."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_space_limit, data_equivalence
from gymnasium.utils.passive_env_checker import (
    check_action_space,
    check_obs,
    check_observation_space,
    env_reset_passive_checker,
)
from gymnasium.wrappers.vector import RecordEpisodeStatistics
from pettingzoo.test import parallel_api_test

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.marl_api import AGENTS, RUNNING, parallel_env, vector_env
from hybrid_transport.task.rewards import OUTCOMES

EPISODE_SECONDS = 0.5  # 10 control steps: short episodes reach the autoreset quickly


@pytest.fixture(scope="module")
def short_scenario():
    scenario = load_scenario("scenarios/quickstart.toml")
    return scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_SECONDS))


def test_parallel_env_passes_pettingzoo_api_test():
    env = parallel_env("scenarios/quickstart.toml")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=1000)
    env.close()
    assert not [str(w.message) for w in caught if "pettingzoo" in w.filename], "PettingZoo's API test warned"


def test_parallel_episode_spaces_state_and_infos(short_scenario):
    env = parallel_env(short_scenario)
    obs, infos = env.reset(seed=3)
    assert env.agents == list(AGENTS) and set(infos) == set(AGENTS)
    rng = np.random.default_rng(0)
    steps = 0
    while env.agents:
        for agent in AGENTS:
            assert env.observation_space(agent).contains(obs[agent]), f"{agent}'s observation is outside its space"
        state = env.state()
        assert env.state_space.contains(state)
        # state() is robot 0's critic input: its observation, then robot 1's, then its privileged information p_0.
        np.testing.assert_array_equal(state[:27], obs["robot_0"])
        np.testing.assert_array_equal(state[27:54], obs["robot_1"])
        np.testing.assert_array_equal(state[54:], env.env._priv[0, 0])
        actions = {agent: rng.uniform(-1, 1, 6).astype(np.float32) for agent in AGENTS}
        obs, rewards, terminated, truncated, infos = env.step(actions)
        steps += 1
        assert all(isinstance(r, float) and np.isfinite(r) for r in rewards.values())
        for agent in AGENTS:
            assert {"interventions", "filter_status", "limit_violations", "success", "outcome"} <= set(infos[agent])
        # The last observation of the episode carries the action just taken, not the next episode's zeros.
        np.testing.assert_allclose(obs["robot_1"][:6], actions["robot_1"], atol=1e-6)
    assert steps == short_scenario.episode_steps
    assert all(truncated.values()) and not any(terminated.values())
    assert all(infos[agent]["outcome"] in OUTCOMES for agent in AGENTS)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(actions)
    obs, _ = env.reset()
    assert env.agents == list(AGENTS)
    with pytest.raises(ValueError, match=r"missing \['robot_1'\]"):
        env.step({"robot_0": np.zeros(6)})
    _, _, _, _, infos = env.step({agent: np.zeros(6) for agent in AGENTS})
    assert infos["robot_0"]["outcome"] == RUNNING
    env.close()


def test_parallel_env_same_seed_same_episode(short_scenario):
    runs = []
    for _ in range(2):
        env = parallel_env(short_scenario)
        obs, _ = env.reset(seed=11)
        trace = [env.state().copy()]
        for _ in range(4):
            obs, rewards, *_ = env.step({agent: np.full(6, 0.3, dtype=np.float32) for agent in AGENTS})
            trace.append(env.state().copy())
        env.close()
        runs.append(np.stack(trace))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_vector_env_passes_gymnasium_checks(short_scenario):
    env = vector_env(short_scenario, num_envs=3)
    assert env.num_envs == 6
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every Gymnasium check below reports through warnings
        check_observation_space(env.single_observation_space)
        check_action_space(env.single_action_space)
        check_space_limit(env.single_action_space, "action")
        obs, info = env_reset_passive_checker(env, seed=5)
    again, _ = env.reset(seed=5)
    assert data_equivalence(obs, again, exact=True), "the same seed gave another first observation"
    assert info["critic_obs"].shape == (6, 2 * 27 + env.env.priv_dim) and info["_critic_obs"].all()
    # sub-environment 2 k + i is robot i of environment k: its critic input ends with its own p_i
    np.testing.assert_array_equal(info["critic_obs"][:, 54:], env.env._priv.reshape(6, -1))
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        check_obs(obs, env.observation_space, "step")
        assert reward.shape == (6,) and terminated.dtype == bool and truncated.dtype == bool
    env.close()


def test_vector_env_rows_are_robots_of_the_batched_env(short_scenario):
    """Sub-environment 2 k + i is robot i of environment k: the adapter's numbers are TransportEnv's."""
    vector = vector_env(short_scenario, num_envs=2)
    batched = TransportEnv(short_scenario, num_envs=2)
    obs, _ = vector.reset(seed=2)
    out = batched.reset(seed=2)
    np.testing.assert_array_equal(obs, out.obs.reshape(4, 27))
    actions = np.random.default_rng(1).uniform(-1, 1, (4, 6))
    obs, reward, *_ = vector.step(actions)
    out = batched.step(actions.reshape(2, 2, 6))
    np.testing.assert_array_equal(obs, out.obs.reshape(4, 27))
    np.testing.assert_allclose(reward, out.reward.reshape(4))
    vector.close()
    batched.close()


def test_vector_env_same_step_autoreset(short_scenario):
    env = RecordEpisodeStatistics(vector_env(short_scenario, num_envs=2))
    env.reset(seed=0)
    rng = np.random.default_rng(4)
    for step in range(1, short_scenario.episode_steps + 1):
        actions = rng.uniform(-1, 1, (4, 6))
        obs, reward, terminated, truncated, info = env.step(actions)
        if step < short_scenario.episode_steps:
            assert "final_obs" not in info
    assert truncated.all() and not terminated.any()
    assert info["_final_obs"].all() and info["_final_info"].all()
    for j in range(4):
        final = info["final_obs"][j]
        np.testing.assert_allclose(final[:6], actions[j], atol=1e-6)  # the finished episode's last observation
        np.testing.assert_array_equal(obs[j][:6], 0.0)  # the next episode's first: no previous action
    final_info = info["final_info"]
    assert set(final_info["outcome"]) <= set(OUTCOMES)
    assert final_info["final_critic_obs"].shape == (4, 2 * 27 + env.env.env.priv_dim)
    # Gymnasium's own episode statistics (SAME_STEP mode) agree with the environment's episode totals.
    np.testing.assert_allclose(info["episode"]["r"], final_info["episode_return"], rtol=1e-5)
    np.testing.assert_array_equal(info["episode"]["l"], short_scenario.episode_steps)
    env.close()


def test_vector_env_refuses_wrong_action_shape(short_scenario):
    env = vector_env(short_scenario, num_envs=1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(num_envs, 6\) = \(2, 6\)"):
        env.step(np.zeros((1, 2, 6)))
    env.close()


def test_observations_stay_in_their_bounds_without_the_safety_filter(short_scenario):
    """Bang-bang commands with the filter off drive joints onto their stops; the bounded slices still hold."""
    env = vector_env(short_scenario, safety_filter=False, num_envs=2)
    obs, _ = env.reset(seed=8)
    rng = np.random.default_rng(8)
    for _ in range(3 * short_scenario.episode_steps):
        obs, *_ = env.step(np.sign(rng.uniform(-1, 1, (4, 6))))
        assert env.observation_space.contains(obs)
    env.close()
