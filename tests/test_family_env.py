"""The environment with a procedural family and the descriptor privileged information: known values, episodes
drawn from the pool by seed, and a reward whose grasp terms read the episode's own object."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controllers.registry import controller_factory
from hybrid_transport.config.scenario import ScenarioError, parse_scenario
from hybrid_transport.evaluation.episodes import (
    FAMILY_OBJECT,
    controller_commands,
    object_scenario,
    run_episodes,
    tell_object_knowledge,
)
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.sim.object_family import MEMBERS
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.marl_api import privileged_bounds
from hybrid_transport.task.observations import DESCRIPTOR_DIM, DESCRIPTOR_NAMES
from learning.dereco.methods import actor_from_spec
from learning.policy_controller import PolicyController


def _scenario(family_share: float = 1.0, **objects):
    document = {
        "objects": {"names": ["bar", "cylinder", "board"], "privileged": "descriptor", **objects},
        "family": {"share": family_share, "pool_size": 64},
        "sim": {"num_envs": 4},
    }
    return parse_scenario(document)


def test_descriptor_p_has_known_values_for_the_bar_the_cylinder_and_the_board():
    env = TransportEnv(_scenario(family_share=0.0), num_envs=12)
    out = env.reset(seed=0)
    octagon_fill = 8 * math.sin(math.pi / 32)  # the 64-gon the catalog's cylinder is measured as, over its square
    expected = {  # own grasp (x, y, z), partner's x, width, height, fill, length, centre of mass (x, y)
        "bar": [-0.25, 0.0, 0.008, 0.25, 0.04, 0.04, 1.0, 0.6, 0.0, 0.0],
        "cylinder": [-0.15, 0.0, 0.008, 0.15, 0.044, 0.044, octagon_fill, 0.40, 0.0, 0.0],
        "board": [-0.35, 0.0, 0.008, 0.35, 0.06, 0.04, 1.0, 0.8, 0.0, 0.0],
    }
    assert out.priv.shape == (12, 2, DESCRIPTOR_DIM) and env.priv_dim == len(DESCRIPTOR_NAMES)
    seen = set()
    for k, params in enumerate(env.episode_params):
        seen.add(params.object_name)
        for robot in range(2):  # each robot sees its own end the same way (robot 1's view turned by pi)
            np.testing.assert_allclose(out.priv[k, robot, :10], expected[params.object_name], atol=1e-6)
            np.testing.assert_allclose(out.priv[k, robot, 10:], [params.mass, params.friction], rtol=1e-6)
    assert seen == set(expected)


def test_an_asymmetric_instance_gives_each_robot_its_own_end():
    env = TransportEnv(_scenario(), num_envs=16)
    out = env.reset(seed=3)
    for k, params in enumerate(env.episode_params):
        grasp = params.instance.spec.grasp_points
        assert out.priv[k, 0, 0] == pytest.approx(grasp[0, 0]) and out.priv[k, 1, 0] == pytest.approx(-grasp[1, 0])
        assert out.priv[k, 0, 3] == pytest.approx(grasp[1, 0]) and out.priv[k, 1, 3] == pytest.approx(-grasp[0, 0])
        com = params.instance.inertial_pos
        assert out.priv[k, 0, 8] == pytest.approx(com[0]) and out.priv[k, 1, 8] == pytest.approx(-com[0])


def test_family_episodes_come_from_the_pool_by_seed_and_tell_the_oracle_their_own_object():
    first, again = TransportEnv(_scenario(), num_envs=4), TransportEnv(_scenario(), num_envs=4)
    first.reset(seed=5)
    again.reset(seed=5)
    assert first.episode_params == again.episode_params
    pool = {id(instance) for instance in first.family_pool}
    for params, knowledge in zip(first.episode_params, first.object_knowledge()):
        assert params.object_name == f"family/{params.instance.member}" and id(params.instance) in pool
        assert knowledge.spec is params.instance.spec
        np.testing.assert_array_equal(knowledge.center_of_mass, params.instance.inertial_pos)
    # the pool avoids every evaluation object; the prior is the mean over it
    assert len(first.family_pool) == 64
    prior = first.prior_privileged_information()
    assert prior.shape == (2, DESCRIPTOR_DIM) and np.all(np.isfinite(prior))


def test_the_grasp_terms_pay_at_the_instances_own_grasp_point_and_nothing_elsewhere():
    """The team grasp (the reward's grasp terms) is a squeeze within the grasp radius of the episode's own grasp
    points, checked step by step: the oracle pinches each instance where the instance says (paid), the blind
    scripted controller pinches where the catalog's bar is held (not paid where that is elsewhere)."""
    scenario = _scenario()
    radius = scenario.reward_parameters().grasp_radius
    paid = unpaid_squeezes = 0
    for name in ("oracle", "scripted"):
        env = TransportEnv(scenario, num_envs=4)
        controller = controller_factory(name, scenario)()
        out = env.reset(seed=11)
        controller.reset(4)
        tell_object_knowledge(controller, env, None)
        for _ in range(150):
            params = list(env.episode_params)
            out = env.step(controller_commands(controller, out))
            own = np.stack([p.instance.spec.grasp_points for p in params])
            near = np.linalg.norm(out.info["hand_in_object_frame"] - own, axis=-1) < radius
            running = ~out.done
            expected = (out.info["hand_squeezes"] & near).all(axis=1)
            np.testing.assert_array_equal(out.info["team_grasp"][running], expected[running])
            paid += int(out.info["team_grasp"][running].sum())
            unpaid_squeezes += int((out.info["hand_squeezes"].all(axis=1) & ~near.all(axis=1))[running].sum())
            if out.done.any():
                controller.reset(4, out.done)
                tell_object_knowledge(controller, env, out.done)
    assert paid > 0 and unpaid_squeezes > 0


def test_evaluation_runs_the_family_and_records_each_instance():
    scenario = _scenario()
    records, _ = run_episodes(scenario, controller_factory("scripted", scenario), FAMILY_OBJECT, trials=4, seed=0)
    assert len(records) == 4
    for record in records:
        assert record.object_name == FAMILY_OBJECT and record.shape["member"] in MEMBERS
        assert {"ballast", "ballast_x"} <= set(record.shape)
    catalog_only = object_scenario(scenario, "bar", 2)
    assert catalog_only.family.share == 0.0 and catalog_only.objects.names == ("bar",)
    with pytest.raises(ValueError, match="has no object family"):
        object_scenario(dataclasses.replace(scenario, family=dataclasses.replace(scenario.family, share=0.0)),
                        FAMILY_OBJECT, 2)


def test_a_family_scenario_refuses_a_one_hot_vocabulary_with_the_descriptor():
    with pytest.raises(ScenarioError, match="objects.one_hot_shapes' has no use"):
        _scenario(one_hot_shapes=["bar"])


def test_a_descriptor_policy_reads_p_as_it_is_and_refuses_a_one_hot_scenario():
    spec = {"obs_dim": 27, "priv_dim": DESCRIPTOR_DIM, "act_dim": 6, "uses_priv": True, "recurrent": False}
    checkpoint = {"method": "mappo_w_pi", "stage": "mappo", "actor": actor_from_spec(spec).state_dict(),
                  "actor_spec": spec, "one_hot_shapes": ["bar", "cylinder", "board"], "privileged": "descriptor",
                  "priv_dim": DESCRIPTOR_DIM}
    controller = PolicyController(checkpoint)
    scenario = _scenario()
    controller.check_scenario(scenario)
    env = TransportEnv(scenario, num_envs=3)
    out = env.reset(seed=0)
    controller.reset(3)
    np.testing.assert_array_equal(controller.policy_priv(out.priv), out.priv)  # no random one-hot for a descriptor
    with pytest.raises(ValueError, match="objects.privileged = 'one_hot', the policy was trained with 'descriptor'"):
        controller.check_scenario(parse_scenario({}))
    # the multi-agent adapters' state space holds the descriptor p
    low, high = privileged_bounds(env)
    assert np.all(out.priv >= low) and np.all(out.priv <= high)


def test_dereco_trains_on_the_family_with_the_descriptor_end_to_end(tmp_path):
    """The procedural experiment's pipeline on a tiny budget: the three stages run on family instances with the
    descriptor p, and the shipped policy says what p it reads and runs as a controller on the family."""
    from learning.dereco.stages import train
    from learning.runs.checkpoints import load_checkpoint
    from learning.runs.experiment import BudgetSection, EvaluationSection, ExpertStartsSection, load_experiment

    experiment = load_experiment(scenarios_dir() / "experiments" / "dereco_procedural.toml")
    scenario = experiment.load_scenario()
    assert scenario.family.share == 1.0 and scenario.objects.privileged == "descriptor"
    scenario = scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=1.0),
                                sim=dataclasses.replace(scenario.sim, num_envs=2),
                                family=dataclasses.replace(scenario.family, pool_size=16))
    experiment = experiment.replace(
        budget=BudgetSection(steps=200, stage3_fraction=0.2, num_envs=2, checkpoint_every=1),
        mappo=dataclasses.replace(experiment.mappo, rollout_length=10, ppo_epochs=1, num_minibatches=1),
        expert_starts=ExpertStartsSection(fraction=0.0),
        stage2=dataclasses.replace(experiment.stage2, episodes=4, epochs=2, batch_size=4, early_steps=5,
                                   dagger_rounds=1),
        evaluation=EvaluationSection(every=5, trials=1, final_trials=1))
    policy = train(scenario, experiment, tmp_path, method="dereco", seed=0, progress=False)
    checkpoint = load_checkpoint(policy)
    assert checkpoint["privileged"] == "descriptor" and checkpoint["priv_dim"] == DESCRIPTOR_DIM
    records, _ = run_episodes(scenario, lambda: PolicyController(checkpoint), FAMILY_OBJECT, trials=2, seed=0)
    assert len(records) == 2 and all(record.shape is not None for record in records)
