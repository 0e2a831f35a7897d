"""The delayed-privilege teacher wrapper: p withheld from the actor, not from the critic, for a drawn stretch."""

import dataclasses

import numpy as np
import pytest
from conftest import drive_oracle

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.delayed_privilege import DelayedPrivilege, prior_privileged_information
from learning.runs.training_log import RolloutMonitor

EPISODE_STEPS = 12


@pytest.fixture(scope="module")
def env():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    scenario = scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_STEPS * 0.05))
    transport = TransportEnv(scenario, num_envs=4)
    yield transport
    transport.close()


def test_the_prior_is_the_expectation_of_p_over_the_training_draws(env):
    both = prior_privileged_information(env)
    assert both.shape == (2, env.priv_dim) and np.array_equal(both[0], both[1])  # the one-hot p: one for both
    prior = both[0]
    shapes = env.one_hot_shapes
    assert prior[: len(shapes)] == pytest.approx([1.0 / len(shapes)] * len(shapes))  # three shapes, uniform
    assert prior[len(shapes)] == pytest.approx(np.mean(env.scenario.randomization.mass))
    assert prior[len(shapes) + 1] == pytest.approx(np.mean(env.scenario.randomization.friction))
    extents = np.mean([env.scene.shapes[name].spec.extents() for name in env.scenario.objects.names], axis=0)
    assert prior[len(shapes) + 2 :] == pytest.approx(extents)


def _hidden_and_shown(output, prior, obs_dim):
    """Per environment: whether the actor's p is the prior, and whether it is the true p (the critic's p_i, each
    robot's own row); both robots of an environment are hidden or shown together."""
    assert output.priv.shape == output.critic_obs[:, :, 2 * obs_dim :].shape  # (N, A, P)
    hidden = np.all(output.priv == prior, axis=-1)
    shown = np.all(output.priv == output.critic_obs[:, :, 2 * obs_dim :], axis=-1)
    assert np.array_equal(hidden[:, 0], hidden[:, 1]) and np.array_equal(shown[:, 0], shown[:, 1])
    return hidden[:, 0], shown[:, 0]


def test_the_actor_sees_the_prior_until_the_drawn_step_and_the_critic_always_sees_p(env):
    wrapped = DelayedPrivilege(RolloutMonitor(env), env, fraction=1.0, max_steps=5)
    zero = np.zeros((env.num_envs, env.num_agents, env.act_dim))
    outputs = [wrapped.reset(seed=3)] + [wrapped.step(zero) for _ in range(EPISODE_STEPS + 3)]
    first_episode_reveal = None
    for t, output in enumerate(outputs[:EPISODE_STEPS]):
        hidden, shown = _hidden_and_shown(output, wrapped.prior, env.obs_dim)
        assert np.all(hidden | shown)
        if first_episode_reveal is None:
            first_episode_reveal = np.where(hidden, EPISODE_STEPS, t)
        else:
            first_episode_reveal = np.where(~hidden & (first_episode_reveal == EPISODE_STEPS), t,
                                            first_episode_reveal)
        # once shown, p stays shown for the rest of the episode
        assert np.all(shown | (first_episode_reveal > t))
    assert np.all((first_episode_reveal >= 1) & (first_episode_reveal <= 5))  # k ~ U{1..5}, fraction 1
    # a new episode withholds p again from its first step
    assert np.all(outputs[EPISODE_STEPS].priv == wrapped.prior)
    assert wrapped.obs_dim == env.obs_dim and callable(wrapped.pop)  # the rest passes through


def test_without_delay_the_actor_sees_the_true_p_and_draws_are_seeded(env):
    plain = DelayedPrivilege(RolloutMonitor(env), env, fraction=0.0, max_steps=5)
    output = plain.reset(seed=1)
    np.testing.assert_array_equal(output.priv, output.critic_obs[:, :, 2 * env.obs_dim :])
    draws = []
    for _ in range(2):
        delayed = DelayedPrivilege(RolloutMonitor(env), env, fraction=0.5, max_steps=50)
        delayed.reset(seed=9)
        draws.append(delayed._reveal_step.copy())
    np.testing.assert_array_equal(draws[0], draws[1])
    with pytest.raises(ValueError, match="fraction"):
        DelayedPrivilege(RolloutMonitor(env), env, fraction=1.5, max_steps=5)


class _ProbesAt:
    """The environment with ``info["hand_probes_object"]`` set by the test: robot 1 of env ``e`` probes at the
    steps ``schedule[e]`` (counted from the reset, 1 = the first step's output)."""

    def __init__(self, env, schedule):
        self.env, self.schedule, self.t = env, schedule, 0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None):
        self.t = 0
        return self.env.reset(seed=seed)

    def step(self, actions):
        output = self.env.step(actions)
        self.t += 1
        probes = np.zeros((self.env.num_envs, 2), dtype=bool)
        for e, steps in self.schedule.items():
            probes[e, 1] = self.t in steps
        output.info["hand_probes_object"] = probes
        return output


def test_contact_reveal_shows_p_from_the_first_probe_on_and_never_by_waiting(env):
    schedule = {0: {3}, 1: {5, 7}, 2: {EPISODE_STEPS}}  # env 2 probes only at its episode's last step; env 3 never
    wrapped = DelayedPrivilege(_ProbesAt(RolloutMonitor(env), schedule), env, fraction=1.0, max_steps=1,
                               reveal="contact")
    zero = np.zeros((env.num_envs, env.num_agents, env.act_dim))
    outputs = [wrapped.reset(seed=3)] + [wrapped.step(zero) for _ in range(EPISODE_STEPS + 2)]
    hidden, shown = (np.array(part) for part in zip(*(_hidden_and_shown(o, wrapped.prior, env.obs_dim)
                                                      for o in outputs)))
    assert np.all(shown | hidden)
    first_shown = [int(np.argmax(shown[:EPISODE_STEPS, e])) if shown[:EPISODE_STEPS, e].any() else None
                   for e in range(env.num_envs)]
    assert first_shown == [3, 5, None, None]  # max_steps = 1 would have shown p at step 1: not used here
    assert np.all(shown[3:EPISODE_STEPS, 0]) and np.all(shown[5:EPISODE_STEPS, 1])  # once shown, it stays
    # env 2's probe at its last step is its finished episode's: the next episode starts hidden again
    assert np.all(hidden[EPISODE_STEPS:, :])
    with pytest.raises(ValueError, match="reveal must be one of random, contact"):
        DelayedPrivilege(RolloutMonitor(env), env, fraction=0.5, max_steps=5, reveal="later")


def test_contact_reveal_shows_p_from_the_first_step_of_an_episode_started_after_a_probe(scenario):
    # an expert snapshot taken in the grasp: a student starting there would remember the contact, so its teacher
    # sees the true p from the episode's first step; one taken before any contact starts with the prior
    with TransportEnv(scenario, num_envs=1) as expert_env:
        snapshots = [expert_env.snapshot(0) for step, _ in drive_oracle(expert_env, 60) if step in (5, 60)]
    assert [s.probed for s in snapshots] == [False, True]
    with TransportEnv(scenario, num_envs=2) as env:
        for snapshot in snapshots:
            env.set_start_states([snapshot], 1.0)
            wrapped = DelayedPrivilege(RolloutMonitor(env), env, fraction=1.0, max_steps=1, reveal="contact")
            hidden, shown = _hidden_and_shown(wrapped.reset(seed=0), wrapped.prior, env.obs_dim)
            assert np.all(shown) if snapshot.probed else np.all(hidden)
