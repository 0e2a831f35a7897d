"""A trained policy as a Controller: deterministic bounded actions, recurrent resets, random one-hots for unseen
shapes, and evaluation through hybrid_transport.evaluation.episodes."""

import dataclasses

import numpy as np
import pytest
import torch

from controllers.registry import controller_factory
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.episodes import evaluate
from hybrid_transport.paths import scenarios_dir
from learning.dereco.methods import actor_from_spec
from learning.policy_controller import PolicyController
from learning.runs.checkpoints import save_checkpoint
from learning.runs.policy_evaluation import evaluate_policy, seed_overlap

OBS_DIM, PRIV_DIM, ACT_DIM, SHAPES = 27, 8, 6, ["bar", "cylinder", "board"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def policy_checkpoint(*, uses_priv: bool, recurrent: bool, seed: int = 0) -> dict:
    """A policy checkpoint of an untrained actor whose mean layer is scaled up, so that actions saturate."""
    spec = {"obs_dim": OBS_DIM, "priv_dim": PRIV_DIM, "act_dim": ACT_DIM, "uses_priv": uses_priv,
            "recurrent": recurrent}
    torch.manual_seed(seed)
    actor = actor_from_spec(spec)
    with torch.no_grad():
        actor.mean_layer.weight.mul_(1e4)
    method = "mappo_w_pi" if uses_priv else ("mappo_wo_pi_lstm" if recurrent else "mappo_wo_pi")
    return {"method": method, "stage": "mappo", "actor": actor.state_dict(), "actor_spec": spec,
            "one_hot_shapes": SHAPES, "priv_dim": PRIV_DIM, "training_seed_ranges": [[10**9, 10**9 + 100]]}


def observations(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 2, OBS_DIM)).astype(np.float32)


def seen_priv(n: int) -> np.ndarray:
    """p of a bar for both robots of n environments, (n, 2, PRIV_DIM)."""
    priv = np.zeros((n, 2, PRIV_DIM), dtype=np.float32)
    priv[..., 0] = 1.0  # a bar
    priv[..., 3:] = [0.5, 0.7, 0.6, 0.05, 0.05]
    return priv


@pytest.mark.parametrize("uses_priv,recurrent", [(True, False), (False, False), (False, True)])
def test_actions_are_bounded_deterministic_means_of_the_right_shape(uses_priv, recurrent):
    controller = PolicyController(policy_checkpoint(uses_priv=uses_priv, recurrent=recurrent))
    assert controller.uses_priv == uses_priv
    controller.reset(5)
    obs = observations(5, 0)
    priv = seen_priv(5) if uses_priv else None
    actions = controller.act(obs, priv)
    assert actions.shape == (5, 2, ACT_DIM)
    assert np.all(np.abs(actions) <= 1.0) and np.abs(actions).max() > 0.99  # saturated, still inside [-1, 1]
    again = PolicyController(policy_checkpoint(uses_priv=uses_priv, recurrent=recurrent))
    again.reset(5)
    np.testing.assert_array_equal(again.act(obs, priv), actions)  # no sampling: the Gaussian's mean


def test_each_robot_reads_its_own_privileged_row_and_the_old_per_environment_shape_is_refused():
    controller = PolicyController(policy_checkpoint(uses_priv=True, recurrent=False))
    controller.reset(3)
    obs, priv = observations(3, 0), seen_priv(3)
    actions = controller.act(obs, priv)
    other = priv.copy()
    other[:, 1, 3] = 0.9  # robot 1's mass only
    changed = controller.act(obs, other)
    np.testing.assert_array_equal(changed[:, 0], actions[:, 0])
    assert not np.array_equal(changed[:, 1], actions[:, 1])
    with pytest.raises(ValueError, match=r"priv must have shape \(num_envs, 2, priv_dim\) = \(3, 2, 8\), got \(3, 8\)"):
        controller.act(obs, priv[:, 0])


def test_recurrent_state_is_reset_per_environment():
    controller = PolicyController(policy_checkpoint(uses_priv=False, recurrent=True))
    fresh = PolicyController(policy_checkpoint(uses_priv=False, recurrent=True))
    controller.reset(2)
    fresh.reset(2)
    for seed in range(3):
        controller.act(observations(2, seed))
    controller.reset(2, mask=np.array([True, False]))
    obs = observations(2, 10)
    after_reset, first_step = controller.act(obs), fresh.act(obs)
    np.testing.assert_allclose(after_reset[0], first_step[0], atol=1e-6)  # env 0 starts afresh
    assert not np.allclose(after_reset[1], first_step[1])  # env 1 remembers its history


def test_pi_policy_gets_a_random_one_hot_per_episode_for_unseen_shapes():
    controller = PolicyController(policy_checkpoint(uses_priv=True, recurrent=False), seed=3)
    n = 60
    controller.reset(n)
    unseen = seen_priv(n)
    unseen[..., :3] = 0.0  # the environment's one-hot of an object outside the training shapes
    unseen[: n // 2, :, :3] = seen_priv(n // 2)[..., :3]  # the first half are bars
    given = controller.policy_priv(unseen)
    assert given.shape == (n, 2, PRIV_DIM)
    one_hot = given[..., :3]
    assert np.all(one_hot.sum(axis=-1) == 1.0) and set(np.unique(one_hot)) == {0.0, 1.0}
    np.testing.assert_array_equal(one_hot[:, 0], one_hot[:, 1])  # both robots of an episode get the same one
    np.testing.assert_array_equal(one_hot[: n // 2, :, 0], 1.0)  # seen shapes keep their one-hot
    drawn = one_hot[n // 2 :, 0].argmax(axis=-1)
    assert set(drawn) == {0, 1, 2}  # uniform over the training shapes: 30 draws cover all three
    np.testing.assert_array_equal(given[..., 3:], unseen[..., 3:])  # mass, friction, extents untouched
    np.testing.assert_array_equal(controller.policy_priv(unseen), given)  # fixed for the episode
    controller.reset(n, mask=np.arange(n) >= n - 10)
    redrawn = controller.policy_priv(unseen)[..., :3]
    np.testing.assert_array_equal(redrawn[:, 0], redrawn[:, 1])
    np.testing.assert_array_equal(redrawn[: n - 10], one_hot[: n - 10])  # other episodes keep theirs
    with pytest.raises(ValueError, match="privileged"):
        controller.act(observations(n, 0))


def test_loading_checks_the_one_hot_vocabulary(tmp_path):
    path = save_checkpoint(tmp_path / "policy.pt", policy_checkpoint(uses_priv=True, recurrent=False))
    scenario = load_scenario(scenarios_dir() / "eval_unseen.toml")
    assert PolicyController.from_checkpoint(checkpoint=tmp_path, scenario=scenario).uses_priv
    other = scenario.replace(objects=dataclasses.replace(scenario.objects, one_hot_shapes=("bar", "board")))
    with pytest.raises(ValueError, match="one_hot_shapes"):
        PolicyController.from_checkpoint(checkpoint=path, scenario=other)


def short_scenario(name: str, objects: tuple[str, ...]):
    scenario = load_scenario(scenarios_dir() / name)
    return scenario.replace(
        objects=dataclasses.replace(scenario.objects, names=objects),
        task=dataclasses.replace(scenario.task, episode_seconds=0.5),
        sim=dataclasses.replace(scenario.sim, num_envs=2),
    )


def test_evaluation_runs_a_pi_policy_on_unseen_shapes_and_the_registry_builds_it(tmp_path):
    path = save_checkpoint(tmp_path / "policy.pt", policy_checkpoint(uses_priv=True, recurrent=False))
    scenario = short_scenario("eval_unseen.toml", ("hexagon",))
    make = controller_factory("policy", scenario, {"checkpoint": str(path)})
    result = evaluate(scenario, make, trials=2)
    hexagon = result["objects"]["hexagon"]
    assert hexagon["trials"] == 2 and hexagon["split"] == "unseen"
    assert hexagon["success_rate"] + sum(hexagon["failures"].values()) == pytest.approx(1.0)

    results = evaluate_policy(path, scenario, trials=2, name="w PI")
    assert list(results) == ["scenario", "provenance", "controllers"] and list(results["controllers"]) == ["w PI"]
    assert (results["controllers"]["w PI"]["controller"], results["controllers"]["w PI"]["label"]) == ("policy", "w PI")
    assert results["controllers"]["w PI"]["objects"]["hexagon"]["trials"] == 2
    assert results["controllers"]["w PI"]["privilege"] == "true"
    contact = evaluate_policy(path, scenario, trials=2, name="w PI", privilege="contact")
    assert contact["controllers"]["w PI"]["privilege"] == "contact"
    blind = save_checkpoint(tmp_path / "blind.pt", policy_checkpoint(uses_priv=False, recurrent=False))
    with pytest.raises(ValueError, match="reads none"):
        evaluate_policy(blind, scenario, trials=1, privilege="prior")


def test_evaluation_refuses_training_seeds(tmp_path):
    path = save_checkpoint(tmp_path / "policy.pt", policy_checkpoint(uses_priv=False, recurrent=False))
    scenario = short_scenario("eval_seen.toml", ("bar", "board"))
    clash = scenario.replace(evaluation=dataclasses.replace(scenario.evaluation, seed=10**9 + 50))
    assert seed_overlap(clash, [[10**9, 10**9 + 100]]) == [10**9 + 50]
    assert seed_overlap(scenario, [[10**9, 10**9 + 100]]) == []
    with pytest.raises(ValueError, match="used in training"):
        evaluate_policy(path, clash, trials=1)


def test_the_contact_reveal_teacher_sees_the_prior_until_its_episode_probes_the_object():
    from hybrid_transport.evaluation.episodes import controller_commands
    from hybrid_transport.task.env_api import EnvOutput
    from learning.runs.held_out import ContactRevealController

    prior = np.full(PRIV_DIM, 0.25, dtype=np.float32)
    teacher = ContactRevealController(policy_checkpoint(uses_priv=True, recurrent=False), prior)
    teacher.reset(3)
    truth = seen_priv(3)
    np.testing.assert_array_equal(teacher.policy_priv(truth), np.tile(prior, (3, 2, 1)))
    # env 0's robot 1 probes; env 1 probes in the output that ended its episode: that belongs to the old episode
    probes = np.array([[False, True], [True, True], [False, False]])
    out = EnvOutput(obs=observations(3, 0), priv=truth, critic_obs=np.zeros((3, 2, 1)),
                    done=np.array([False, True, False]), info={"hand_probes_object": probes})
    controller_commands(teacher, out)
    seen = teacher.policy_priv(truth)
    np.testing.assert_array_equal(seen[0], truth[0])
    np.testing.assert_array_equal(seen[1:], np.tile(prior, (2, 2, 1)))
    teacher.reset(3, np.array([True, False, False]))  # env 0's next episode: hidden again
    np.testing.assert_array_equal(teacher.policy_priv(truth)[0], np.tile(prior, (2, 1)))
