"""Evaluation results carry every episode's record and their provenance; shipped checkpoints keep loading."""

import dataclasses
import json
import subprocess

import pytest
import torch
from test_policy_controller import policy_checkpoint

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import data_root, scenarios_dir
from hybrid_transport.provenance import provenance, repo_relative
from learning.dereco.stages import encoder_from_state
from learning.policy_controller import PolicyController
from learning.runs.checkpoints import load_checkpoint, save_checkpoint
from learning.runs.policy_evaluation import evaluate_policy

RECORD_KEYS = {"object_name", "seed", "env_index", "episode_index", "mass", "friction", "table_height", "outcome",
               "final_error_m", "interventions", "limit_violations", "episode_return", "shape"}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def short_scenario():
    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    return scenario.replace(objects=dataclasses.replace(scenario.objects, names=("bar", "board")),
                            task=dataclasses.replace(scenario.task, episode_seconds=0.25),
                            sim=dataclasses.replace(scenario.sim, num_envs=2))


def test_results_list_every_episode_paired_across_policies_with_relative_provenance(tmp_path):
    scenario = short_scenario()
    runs = []
    for seed in (0, 1):
        state = {**policy_checkpoint(uses_priv=False, recurrent=False, seed=seed), "provenance": {"git_commit": "x"}}
        path = save_checkpoint(tmp_path / f"policy{seed}.pt", state)
        runs.append(evaluate_policy(path, scenario, trials=3, name=f"p{seed}")["controllers"][f"p{seed}"])
    a, b = runs
    for name in ("bar", "board"):
        episodes_a, episodes_b = a["objects"][name]["episodes"], b["objects"][name]["episodes"]
        assert len(episodes_a) == 3 and all(set(e) == RECORD_KEYS for e in episodes_a)
        assert all(e["object_name"] == name for e in episodes_a)
        # the same episodes, one by one: identity and parameters agree, so outcomes can be paired
        pair_keys = ("seed", "env_index", "episode_index", "mass", "friction", "table_height")
        assert [[e[k] for k in pair_keys] for e in episodes_a] == [[e[k] for k in pair_keys] for e in episodes_b]
        assert len({(e["env_index"], e["episode_index"]) for e in episodes_a}) == 3
        assert a["objects"][name]["success_rate"] == pytest.approx(
            sum(e["outcome"] == "success" for e in episodes_a) / 3)
    json.dumps(a)  # the results are JSON
    assert a["checkpoint"] == str((tmp_path / "policy0.pt").resolve())  # outside the repository: absolute
    assert a["checkpoint_provenance"] == {"git_commit": "x"}
    assert a["provenance"]["scenario"]["path"] == "scenarios/eval_seen.toml"
    assert len(a["provenance"]["scenario"]["sha256"]) == 64


def test_provenance_paths_are_relative_to_the_repository():
    root = data_root()
    assert repo_relative(root / "checkpoints" / "dereco_seed0" / "policy.pt") == "checkpoints/dereco_seed0/policy.pt"
    record = provenance(scenario_file=scenarios_dir() / "train.toml",
                        experiment_file=scenarios_dir() / "experiments" / "dereco.toml", experiment_digest="d")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True).stdout.strip()
    assert record["git_commit"] == head and record["packages"]["torch"].startswith("2.")
    assert record["experiment"] == {"path": "scenarios/experiments/dereco.toml", "digest": "d",
                                    "sha256": record["experiment"]["sha256"]}


@pytest.mark.parametrize("run", ["dereco_seed0", "mappo_wo_pi_seed0"])
def test_shipped_checkpoints_of_the_old_format_still_load(run):
    folder = data_root() / "checkpoints" / run
    for name in ("policy.pt", "stage1.pt"):
        if (folder / name).is_file():
            state = torch.load(folder / name, weights_only=True)
            controller = PolicyController(state)
            assert controller.actor.obs_norm is None  # written before input normalization existed
            controller.reset(1)
            priv = torch.zeros(1, 2, controller.priv_dim).numpy() if controller.uses_priv else None
            assert controller.act(torch.zeros(1, 2, 27).numpy(), priv=priv).shape == (1, 2, 6)
    if (folder / "stage2.pt").is_file():
        encoder = encoder_from_state(load_checkpoint(folder / "stage2.pt"))
        assert encoder.out_dim == 128
