"""Scenario files: the shipped ones load; malformed ones are refused before anything runs, naming the key."""

from __future__ import annotations

import tomllib

import pytest

from hybrid_transport.config.scenario import ScenarioError, load_scenario, parse_scenario
from hybrid_transport.paths import scenarios_dir

SHIPPED = ["train", "eval_seen", "eval_unseen", "quickstart", "real_robot"]
PAPER = ["train", "eval_seen", "eval_unseen", "quickstart"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    scenario = load_scenario(scenarios_dir() / f"{name}.toml")
    assert scenario.name == name
    assert scenario.episode_steps * scenario.sim.control_period == pytest.approx(scenario.task.episode_seconds)
    assert set(scenario.objects.names) <= set(scenario.catalog)


@pytest.mark.parametrize("name", PAPER)
def test_paper_scenarios_leave_the_sensor_models_and_the_servo_variation_off(name):
    scenario = load_scenario(scenarios_dir() / f"{name}.toml")
    sensors = scenario.sensor_settings()
    assert not sensors.force.enabled and not sensors.motion_capture.enabled
    for key in ("servo_kp", "servo_kv", "joint_damping"):
        assert getattr(scenario.randomization, key) == (1.0, 1.0)


def test_real_robot_scenario_is_the_papers_real_robot_test():
    """RQ3's objects and sensors (GelSight at 60 Hz, motion capture at 120 Hz), 100 trials per object, the object
    at the table centre (the scene's start) on one table, and the deployment chain on."""
    scenario = load_scenario(scenarios_dir() / "real_robot.toml")
    assert scenario.objects.names == ("real_board", "frame")
    assert {scenario.catalog[name].split for name in scenario.objects.names} == {"real"}
    assert scenario.evaluation.trials == 100
    low, high = scenario.randomization.table_height
    assert low == high
    sensors = scenario.sensor_settings()
    assert sensors.force.enabled and sensors.force.rate == 60.0 and sensors.force.noise > 0 and sensors.force.bias > 0
    capture = sensors.motion_capture
    assert capture.enabled and capture.rate == 120.0 and capture.position_noise > 0 and capture.latency > 0
    assert scenario.randomization.servo_kp != (1.0, 1.0) and scenario.randomization.joint_damping != (1.0, 1.0)
    chain = scenario.command_filters
    assert chain.enabled and {"latency", "watchdog", "saturation", "accel"} <= set(chain.chain)
    latency = chain.chain["latency"]
    assert latency["delay"] > 0 and latency["jitter"] > 0 and latency["drop_probability"] > 0
    assert set(chain.zones) == {"table", "bases", "grasp_drift"}


def test_training_scenario_is_the_papers():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    assert scenario.objects.names == ("bar", "cylinder", "board")
    assert scenario.randomization.mass == (0.2, 1.0)
    assert scenario.randomization.friction == (0.5, 1.0)
    assert scenario.randomization.table_height == (0.3, 0.6)
    assert scenario.task.goal[2] == 0.8
    assert scenario.task.success_radius == 0.1


def _quickstart() -> dict:
    with open(scenarios_dir() / "quickstart.toml", "rb") as handle:
        return tomllib.load(handle)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.update(colour="red"), "'colour'"),
        (lambda d: d["sim"].update(timestp=0.002), "'sim.timestp'"),
        (lambda d: d["sim"].update(timestep=0.5), "'sim.timestep'"),
        (lambda d: d["sim"].update(num_envs=0), "'sim.num_envs'"),
        (lambda d: d["sim"].update(num_envs=2.5), "'sim.num_envs'"),
        (lambda d: d["sim"].update(control_period=0.0123), "'sim.control_period'"),
        (lambda d: d["objects"].update(names=["bar", "teapot"]), "teapot"),
        (lambda d: d.setdefault("randomization", {}).update(mass=[1.0, 0.2]), "'randomization.mass'"),
        (lambda d: d.setdefault("randomization", {}).update(friction=[0.5, 5.0]), "'randomization.friction[1]'"),
        (lambda d: d["safety_filter"].update(solver="cplex"), "'safety_filter.solver'"),
        (lambda d: d["safety_filter"].update(enabled="yes"), "'safety_filter.enabled'"),
        (lambda d: d["safety_filter"].update(options={"backend": "cuda"}), "'safety_filter.options.backend'"),
        (lambda d: d["command_filters"]["chain"]["accel"].update(max_accel=-1.0), "'command_filters.chain'"),
        (lambda d: d["task"].update(goal=[0.0, 0.4]), "'task.goal'"),
        (lambda d: d["objects"].update(inline={"blob": {"split": "seen", "pieces": []}}), "'blob'"),
        (lambda d: d.update(rewards={"track": -1.0}), "'rewards.track'"),
        (lambda d: d.update(rewards={"lift_step": 3}), "'rewards.lift_step'"),
    ],
)
def test_malformed_scenario_is_refused_naming_the_key(edit, message):
    document = _quickstart()
    edit(document)
    with pytest.raises(ScenarioError) as error:
        parse_scenario(document)
    assert message in str(error.value)


def test_inline_object_is_added_to_the_catalog():
    document = _quickstart()
    document["objects"]["inline"] = {
        "wedge": {
            "split": "unseen",
            "grasp_points": [[-0.2, 0.0, 0.01], [0.2, 0.0, 0.01]],
            "pieces": [{"type": "polygon_prism", "length": 0.5, "points": [[-0.03, 0], [0.03, 0], [0, 0.05]]}],
        }
    }
    document["objects"]["names"] = ["wedge", "bar"]
    scenario = parse_scenario(document)
    assert scenario.catalog["wedge"].split == "unseen"


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")


def test_reward_weights_and_parameters_come_from_the_scenario():
    document = _quickstart()
    document["rewards"] = {"track": 10.0, "tilt_scale": 0.3, "drop_steps": 4}
    document["task"]["lift_height"] = 0.07
    params = parse_scenario(document).reward_parameters()
    assert dict(params.weights) == {"reach": 3.0, "grasp": 4.0, "grasp_team": 7.5, "track": 10.0, "ori": 3.0}
    assert (params.tilt_scale, params.drop_steps, params.lift_height) == (0.3, 4, 0.07)


def test_a_deployment_lends_its_chain_and_sensors_checked_at_the_training_rates():
    import dataclasses

    from hybrid_transport.config.scenario import with_deployment

    train, real_robot = (load_scenario(scenarios_dir() / f"{name}.toml") for name in ("train", "real_robot"))
    composed = with_deployment(train, real_robot)
    assert (composed.command_filters, composed.sensors) == (real_robot.command_filters, real_robot.sensors)
    assert composed.replace(command_filters=train.command_filters, sensors=train.sensors) == train
    # at a 10 ms physics step the 120 Hz motion capture cannot sample: refused naming the key
    coarse = train.replace(sim=dataclasses.replace(train.sim, timestep=0.01))
    with pytest.raises(ScenarioError, match=r"deployment .*real_robot.toml.*'sensors.motion_capture.rate'"):
        with_deployment(coarse, real_robot)
    # a chain written for another control period
    other = real_robot.replace(command_filters=dataclasses.replace(
        real_robot.command_filters, chain={**real_robot.command_filters.chain, "dt": 0.1}))
    with pytest.raises(ScenarioError, match="'command_filters.chain'.*dt"):
        with_deployment(train, other)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_the_safety_filter_backend_is_chosen_in_the_scenario(backend):
    document = _quickstart()
    document["safety_filter"]["options"] = {"backend": backend}
    assert parse_scenario(document).safety_filter_config().backend == backend


def _write_scenario(folder, catalog: str, checkpoint: str):
    """A scenario file ``folder/scenario.toml`` naming a catalog and the policy's checkpoint."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scenario.toml"
    path.write_text(f'[objects]\nnames = ["bar"]\ncatalog = "{catalog}"\n'
                    f'[controller]\nname = "policy"\noptions = {{ checkpoint = "{checkpoint}" }}\n')
    return path


def test_relative_paths_in_a_scenario_are_taken_from_its_folder_wherever_the_command_runs(tmp_path, monkeypatch):
    from controllers.registry import scenario_options
    from hybrid_transport.paths import models_dir

    shared = tmp_path / "project" / "data"
    shared.mkdir(parents=True)
    (shared / "objects.toml").write_bytes((models_dir() / "objects.toml").read_bytes())
    (shared / "policy.pt").write_bytes(b"")
    path = _write_scenario(tmp_path / "project" / "scenarios", "../data/objects.toml", "../data/policy.pt")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    scenario = load_scenario(path)
    assert scenario.objects.catalog == str(shared / "objects.toml")
    assert scenario_options(scenario, "policy")["checkpoint"] == str(shared / "policy.pt")
    # the results folder is an output: relative to the working directory, as before
    assert scenario.output.results_dir == "results"


def test_a_missing_file_of_a_scenario_is_refused_naming_the_value_and_the_resolved_path(tmp_path):
    from controllers.registry import scenario_options

    folder = tmp_path / "scenarios"
    path = _write_scenario(folder, "../nowhere/objects.toml", "ckpt/policy.pt")
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value) == (f"{path}: scenario key 'objects.catalog' = '../nowhere/objects.toml': no file "
                                f"{tmp_path / 'nowhere' / 'objects.toml'} (a relative path is taken from the "
                                "scenario file's folder)")
    path.write_text('[controller]\nname = "policy"\noptions = { checkpoint = "ckpt/policy.pt" }\n')
    with pytest.raises(ScenarioError) as error:
        scenario_options(load_scenario(path), "policy")
    assert str(error.value) == (f"scenario key 'controller.options.checkpoint' = 'ckpt/policy.pt': no file "
                                f"{folder / 'ckpt' / 'policy.pt'} (a relative path is taken from the scenario file's "
                                "folder)")


def test_the_shipped_quickstart_names_its_policy_from_its_own_folder(tmp_path, monkeypatch):
    from controllers.registry import scenario_options

    monkeypatch.chdir(tmp_path)
    checkpoint = scenario_options(load_scenario(scenarios_dir() / "quickstart.toml"), "policy")["checkpoint"]
    assert checkpoint == str(scenarios_dir().parent / "checkpoints" / "table1" / "dereco_seed0" / "policy.pt")


def test_every_safety_filter_option_a_scenario_may_set_is_a_field_of_the_filter_config():
    """safety_filter.options lists SafetyFilterConfig fields by name: a stale name would pass validation and then
    fail inside the filter's constructor."""
    import dataclasses

    from hybrid_transport.config.scenario import SAFETY_FILTER_OPTIONS
    from hybrid_transport.kinematics.safety_filter import SafetyFilterConfig

    fields = {f.name for f in dataclasses.fields(SafetyFilterConfig)}
    assert set(SAFETY_FILTER_OPTIONS) <= fields, set(SAFETY_FILTER_OPTIONS) - fields
    with pytest.raises(ScenarioError, match="intervention_tol"):
        parse_scenario({"name": "stale", "safety_filter": {"options": {"intervention_tol": 0.1}}})
