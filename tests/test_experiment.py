"""Experiment files: the shipped ones load, malformed ones are refused naming the key, overrides are validated."""

import re
import tomllib
from pathlib import Path

import pytest

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from learning.ppo.mappo import MAPPOConfig, PPOSettings
from learning.runs.experiment import TRAIN_MAPPO, apply_overrides, load_experiment, parse_experiment
from learning.runs.validation import ExperimentError

EXPERIMENTS = sorted((scenarios_dir() / "experiments").glob("*.toml"))
MINIMAL = {"name": "x", "scenario": "train.toml", "methods": ["dereco"], "seeds": [0]}


def test_shipped_experiment_files_load_and_name_existing_scenarios():
    assert {p.name for p in EXPERIMENTS} >= {"dereco.toml", "shipped_dereco_seed0.toml",
                                             "shipped_mappo_wo_pi_seed0.toml"}
    for path in EXPERIMENTS:
        experiment = load_experiment(path)
        assert experiment.scenario_path.is_file()
        suffix = next((s for s in ("sim2real", "wide", "procedural") if path.stem.endswith(s)), "")
        assert experiment.load_scenario().name == "_".join(["train", suffix] if suffix else ["train"])
        if experiment.stage1.init_from:  # a continued teacher names a shipped checkpoint
            assert (scenarios_dir().parent / experiment.stage1.init_from).is_file(), path.name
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
        ({"stage1": {"delayed_priv_reveal": "later"}}, "stage1.delayed_priv_reveal"),
        ({"expert_starts": {"expert": "mpc"}}, "expert_starts.expert"),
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
        ({"domain_randomization": 5}, "domain_randomization"),
        ({"domain_randomization": {}}, "domain_randomization"),  # neither a deployment nor a range
        ({"domain_randomization": {"chain": "real_robot.toml"}}, "domain_randomization.chain"),
        ({"domain_randomization": {"deployment": 3}}, "domain_randomization.deployment"),
        ({"domain_randomization": {"latency": {"delay": [0.1, 0.0]}}}, "domain_randomization.latency.delay"),
        ({"domain_randomization": {"latency": {"dely": [0.0, 0.1]}}}, "domain_randomization.latency.dely"),
        ({"domain_randomization": {"latency": {"delay": 0.05}}}, "domain_randomization.latency.delay"),
        ({"domain_randomization": {"latency": {"delay": [0.0, 0.1, 0.2]}}}, "domain_randomization.latency.delay"),
        ({"domain_randomization": {"latency": {"drop_probability": [0.0, 1.0]}}},
         "domain_randomization.latency.drop_probability[1]"),
        ({"domain_randomization": {"lowpass": {"time_constant": [0.0, 0.1]}}},
         "domain_randomization.lowpass.time_constant[0]"),
        ({"domain_randomization": {"force": {"noise": [0.0, 50.0]}}}, "domain_randomization.force.noise[1]"),
        ({"domain_randomization": {"motion_capture": {"latency": [-0.01, 0.01]}}},
         "domain_randomization.motion_capture.latency[0]"),
        ({"domain_randomization": {"servo": {"kp": [0.1, 1.0]}}}, "domain_randomization.servo.kp[0]"),
        ({"domain_randomization": {"sensors": {}}}, "domain_randomization.sensors"),
    ],
)
def test_malformed_experiments_are_refused_naming_the_key(change, named):
    key = re.escape(named)
    with pytest.raises(ExperimentError, match=f"experiment key.*'{key}'|'{key}'.*experiment"):
        parse_experiment({**MINIMAL, **change})


def test_a_reversed_range_is_refused_for_its_order():
    message = r"'domain_randomization.latency.delay' = \[0.1, 0.0\] must have low <= high"
    with pytest.raises(ExperimentError, match=message):
        parse_experiment({**MINIMAL, "domain_randomization": {"latency": {"delay": [0.1, 0.0]}}})


def test_domain_randomization_is_recorded_only_where_the_section_is_given():
    plain = parse_experiment(dict(MINIMAL))
    assert plain.domain_randomization is None and "domain_randomization" not in plain.content()
    table = {"deployment": "real_robot.toml", "latency": {"delay": [0.01, 0.05]}, "servo": {"kp": [0.8, 1.2]}}
    randomized = parse_experiment({**MINIMAL, "domain_randomization": table})
    assert randomized.content()["domain_randomization"] == {"deployment": "real_robot.toml",
                                                           "latency.delay": [0.01, 0.05], "servo.kp": [0.8, 1.2]}
    assert randomized.digest() != plain.digest()
    assert randomized.deployment_path == scenarios_dir() / "real_robot.toml"


def test_the_sim2real_experiments_train_through_the_real_robot_chain_and_sensors():
    real_robot = load_scenario(scenarios_dir() / "real_robot.toml")
    train = load_scenario(scenarios_dir() / "train_sim2real.toml")
    assert train.objects.names[-1] == "real_board" and "frame" not in train.objects.names  # the frame is unseen
    for name, method in (("dereco_sim2real.toml", "dereco"), ("mappo_wo_ae_sim2real.toml", "mappo_wo_ae")):
        experiment = load_experiment(scenarios_dir() / "experiments" / name)
        assert experiment.methods == (method,)
        scenario = experiment.load_scenario()
        assert scenario.command_filters == real_robot.command_filters and scenario.sensors == real_robot.sensors
        assert (scenario.objects, scenario.randomization, scenario.rewards) == \
            (train.objects, train.randomization, train.rewards)
        ranges = experiment.domain_randomization.ranges()
        # each range holds real_robot.toml's value
        chain, sensors = real_robot.command_filters.chain, real_robot.sensor_settings()
        nominal = {"latency.delay": chain["latency"]["delay"], "latency.jitter": chain["latency"]["jitter"],
                   "latency.drop_probability": chain["latency"]["drop_probability"],
                   "force.noise": sensors.force.noise, "force.bias": sensors.force.bias,
                   "force.latency": sensors.force.latency,
                   "motion_capture.position_noise": sensors.motion_capture.position_noise,
                   "motion_capture.orientation_noise": sensors.motion_capture.orientation_noise,
                   "motion_capture.latency": sensors.motion_capture.latency}
        assert set(nominal) <= set(ranges)
        for key, value in nominal.items():
            assert ranges[key][0] <= value <= ranges[key][1], key
        for key, setting in (("servo.kp", "servo_kp"), ("servo.kv", "servo_kv"), ("servo.damping", "joint_damping")):
            low, high = getattr(real_robot.randomization, setting)
            assert ranges[key][0] <= low and high <= ranges[key][1], key


def _experiment_file(tmp_path, table: str) -> Path:
    path = tmp_path / "e.toml"
    path.write_text('name = "e"\nscenario = "train.toml"\nmethods = ["dereco"]\nseeds = [0]\n'
                    f"[domain_randomization]\n{table}\n")
    return path


@pytest.mark.parametrize(
    ("table", "named"),
    [
        ('deployment = "nowhere.toml"', "domain_randomization.deployment"),
        ('deployment = "real_robot.toml"\nlowpass.time_constant = [0.05, 0.1]',
         "domain_randomization.lowpass.time_constant"),  # real_robot.toml's chain has no low-pass
        ("force.noise = [0.0, 0.1]", "domain_randomization.force.noise"),  # train.toml has no force sensors
        ('deployment = "real_robot.toml"\nlatency.delay = [0.0, 0.99]', "domain_randomization.latency"),
    ],
)
def test_ranges_the_training_scenario_cannot_take_are_refused_at_load(tmp_path, table, named):
    with pytest.raises(ExperimentError, match=f"experiment key '{re.escape(named)}"):
        load_experiment(_experiment_file(tmp_path, table))


def test_domain_randomization_overrides_are_validated(tmp_path):
    path = scenarios_dir() / "experiments" / "dereco_sim2real.toml"
    experiment = load_experiment(path, ["domain_randomization.latency.delay=[0.0, 0.08]"])
    assert experiment.domain_randomization.latency.delay == (0.0, 0.08)
    with pytest.raises(ExperimentError, match="domain_randomization.latency.delay"):
        load_experiment(path, ["domain_randomization.latency.delay=[0.08, 0.0]"])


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
    from hybrid_transport.cli.main import main

    monkeypatch.chdir(tmp_path)
    path = scenarios_dir() / "experiments" / "dereco.toml"
    assert main(["train", str(path), "--method", "dereco", "--seed", "0", "--out", "run",
                 "--set", "budget.stepz=10"]) == 2
    assert "experiment key 'budget.stepz'" in capsys.readouterr().err
    assert main(["train", str(path), "--seed", "0", "--out", "run"]) == 2  # the file lists six methods
    assert "option '--method'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything was written
