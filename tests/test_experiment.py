"""Experiment files: the shipped ones load, malformed ones are refused naming the key, overrides are validated."""

import tomllib

import pytest

from hybrid_transport.paths import scenarios_dir
from learning.experiment import TRAIN_MAPPO, apply_overrides, load_experiment, parse_experiment
from learning.mappo import MAPPOConfig, PPOSettings
from learning.validation import ExperimentError

EXPERIMENTS = sorted((scenarios_dir() / "experiments").glob("*.toml"))
MINIMAL = {"name": "x", "scenario": "train.toml", "methods": ["dereco"], "seeds": [0]}


def test_shipped_experiment_files_load_and_name_existing_scenarios():
    assert {p.name for p in EXPERIMENTS} >= {"dereco.toml", "shipped_dereco_seed0.toml",
                                             "shipped_mappo_wo_pi_seed0.toml"}
    for path in EXPERIMENTS:
        experiment = load_experiment(path)
        assert experiment.scenario_path.is_file()
        assert experiment.load_scenario().name == "train"
    shipped = load_experiment(scenarios_dir() / "experiments" / "shipped_dereco_seed0.toml")
    # the settings recorded in checkpoints/dereco_seed0/run.json
    assert (shipped.budget.steps, shipped.budget.stage3_fraction, shipped.mappo.rollout_length,
            shipped.mappo.ppo_epochs, shipped.mappo.num_minibatches, shipped.stage2.episodes) == \
        (5_600_000, 0.142857, 100, 5, 4, 256)
    assert shipped.mappo.lr_schedule == "constant" and not shipped.model.normalize_inputs


def test_omitted_keys_take_the_training_defaults():
    experiment = parse_experiment(dict(MINIMAL))
    assert experiment.mappo == TRAIN_MAPPO
    assert experiment.mappo.lr_schedule == "kl_adaptive" and experiment.mappo.ppo_epochs == 5
    partial = parse_experiment({**MINIMAL, "mappo": {"kl_target": 0.02}})
    assert partial.mappo.kl_target == 0.02 and partial.mappo.rollout_length == TRAIN_MAPPO.rollout_length
    assert PPOSettings().lr_schedule == "constant"  # the class keeps the reference defaults


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"mappo": {"kl_targt": 0.01}}, "mappo.kl_targt"),
        ({"mappo": {"kl_target": "small"}}, "mappo.kl_target"),
        ({"mappo": {"clip_eps": 0.0}}, "mappo.clip_eps"),
        ({"mappo": {"lr_schedule": "cosine"}}, "mappo.lr_schedule"),
        ({"mappo": {"actor_lr": 0.5}}, "mappo.actor_lr"),  # outside [min_lr, max_lr] with kl_adaptive
        ({"mappo": {"rollout_length": 15}}, "mappo.chunk_length"),  # the recurrent chunk must divide it
        ({"stage2": {"readout": "both"}}, "stage2.readout"),
        ({"stage3": {"warmup_iterations": -1}}, "stage3.warmup_iterations"),
        ({"budget": {"steps": 0}}, "budget.steps"),
        ({"budget": {"stage3_fraction": 1.0}}, "budget.stage3_fraction"),
        ({"evaluation": {"every": True}}, "evaluation.every"),
        ({"model": 3}, "model"),
        ({"methods": ["ppo"]}, "methods"),
        ({"methods": []}, "methods"),
        ({"seeds": [0, 0]}, "seeds"),
        ({"seeds": [-1]}, "seeds"),
        ({"stage4": {}}, "stage4"),
    ],
)
def test_malformed_experiments_are_refused_naming_the_key(change, named):
    with pytest.raises(ExperimentError, match=f"experiment key.*'{named}'|'{named}'.*experiment"):
        parse_experiment({**MINIMAL, **change})


def test_overrides_are_validated_like_the_file(tmp_path):
    path = scenarios_dir() / "experiments" / "dereco.toml"
    experiment = load_experiment(path, ["mappo.actor_lr=3e-4", "stage2.readout=embedding", "budget.steps=1000"])
    assert (experiment.mappo.actor_lr, experiment.stage2.readout, experiment.budget.steps) == (3e-4, "embedding", 1000)
    with pytest.raises(ExperimentError, match="mappo.kl_target"):
        load_experiment(path, ["mappo.kl_target=-1"])
    with pytest.raises(ExperimentError, match="section.key=value"):
        load_experiment(path, ["mappo.actor_lr"])
    with open(path, "rb") as stream:
        document = tomllib.load(stream)
    assert apply_overrides(document, ["mappo.actor_lr=1e-3"])["mappo"]["actor_lr"] == 1e-3
    assert document["mappo"]["actor_lr"] == 5e-4  # the document itself is left alone


def test_digest_is_of_the_content_not_the_text(tmp_path):
    text = (scenarios_dir() / "experiments" / "dereco.toml").read_text()
    (tmp_path / "a.toml").write_text(text)
    (tmp_path / "b.toml").write_text("# another comment\n" + text)
    a, b = load_experiment(tmp_path / "a.toml"), load_experiment(tmp_path / "b.toml")
    assert a.digest() == b.digest()
    assert load_experiment(tmp_path / "a.toml", ["mappo.kl_target=0.02"]).digest() != a.digest()


def test_missing_files_are_refused(tmp_path):
    with pytest.raises(ExperimentError, match="does not exist"):
        load_experiment(tmp_path / "none.toml")
    (tmp_path / "e.toml").write_text('name = "e"\nscenario = "nowhere.toml"\nmethods = ["dereco"]\nseeds = [0]\n')
    with pytest.raises(ExperimentError, match="'scenario'"):
        load_experiment(tmp_path / "e.toml")


def test_configurations_built_in_code_are_checked_too():
    with pytest.raises(ExperimentError, match="mappo.kl_stop"):
        MAPPOConfig(kl_stop=-0.1)
    config = MAPPOConfig.from_settings(TRAIN_MAPPO, seed=7, freeze_actor_encoder=True)
    assert config.seed == 7 and config.freeze_actor_encoder and config.kl_target == TRAIN_MAPPO.kl_target


def test_the_train_command_refuses_a_bad_override_naming_the_key(tmp_path, capsys, monkeypatch):
    from hybrid_transport.cli import main

    monkeypatch.chdir(tmp_path)
    path = scenarios_dir() / "experiments" / "dereco.toml"
    assert main(["train", str(path), "--method", "dereco", "--seed", "0", "--out", "run",
                 "--set", "budget.stepz=10"]) == 2
    assert "experiment key 'budget.stepz'" in capsys.readouterr().err
    assert main(["train", str(path), "--seed", "0", "--out", "run"]) == 2  # the file lists six methods
    assert "option '--method'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything was written
