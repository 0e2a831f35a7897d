"""Every input a run reads is checked before the first environment is built.

Each malformed input below goes through the command line as a user would give it: the command must exit
with status 2 and one line naming the file (for scenario keys) and the key, build no environment, write no
file and print no traceback. ``CASES`` is the table the closing note of issue 16 lists.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path

import pytest

import hybrid_transport.task.env
from controllers.registry import check_controller_section
from hybrid_transport.cli.main import main
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.machine_limits import MAX_TRIALS, cpu_count, max_envs
from hybrid_transport.paths import scenarios_dir

NAN = math.nan

#: a valid scenario exercising every section the cases break (command filters configured but disabled)
BASE = {
    "name": "validation",
    "objects": {"names": ["bar"]},
    "task": {"goal": [0.0, 0.4, 0.8], "episode_seconds": 2.0},
    "sim": {"num_envs": 2, "threads": 1},
    "safety_filter": {"enabled": True, "options": {"max_acceleration": [0.5, 0.5, 0.4, 2.5, 3.0]}},
    "command_filters": {
        "enabled": False,
        "chain": {"saturation": {"max_velocity": [0.22, 0.22, 0.2, 1.2, 1.5]}, "latency": {"delay": 0.1}},
    },
    "controller": {"name": "scripted", "options": {"gain": 0.12}, "options_for": {"mpc": {"horizon": 8}}},
    "evaluation": {"trials": 2, "seed": 5},
    "output": {"results_dir": "results/validation"},
}

BOX = {"type": "box", "size": [0.6, 0.04, 0.04]}


def _inline(grasp_z: float = 0.008, grasp_x: float = 0.25, size: list | None = None, **extra) -> dict:
    piece = {"type": "box", "size": size or [0.6, 0.04, 0.04]}
    return {"split": "unseen", "grasp_points": [[-0.25, 0.0, grasp_z], [grasp_x, 0.0, grasp_z]],
            "pieces": [piece], **extra}


# (case id, patch deep-merged into BASE, command line after the scenario file, text the message must hold)
CASES = [
    ("unknown top-level key", {"colour": "red"}, [], "'colour'"),
    ("name not a string", {"name": 3}, [], "'name'"),
    ("typo in a section key", {"sim": {"timestp": 0.002}}, [], "'sim.timestp'"),
    ("timestep out of range", {"sim": {"timestep": 0.5}}, [], "'sim.timestep'"),
    ("num_envs zero", {"sim": {"num_envs": 0}}, [], "'sim.num_envs'"),
    ("num_envs not an integer", {"sim": {"num_envs": 2.5}}, [], "'sim.num_envs'"),
    ("num_envs beyond the machine", {"sim": {"num_envs": 4096}}, [], "'sim.num_envs' = 4096"),
    ("threads beyond the CPUs", {"sim": {"threads": 64}}, [], "'sim.threads' = 64"),
    ("control period not a multiple", {"sim": {"control_period": 0.0123}}, [], "'sim.control_period'"),
    ("trials beyond the limit", {"evaluation": {"trials": 1_000_000}}, [], "'evaluation.trials'"),
    ("negative seed", {"evaluation": {"seed": -1}}, [], "'evaluation.seed'"),
    ("goal with two coordinates", {"task": {"goal": [0.0, 0.4]}}, [], "'task.goal'"),
    ("goal too high", {"task": {"goal": [0.0, 0.4, 5.0]}}, [], "'task.goal[2]'"),
    ("goal off the floor", {"task": {"goal": [10.0, 0.4, 0.8]}}, [], "'task.goal[0]'"),
    ("goal inside the table", {"task": {"goal": [0.0, 0.0, 0.3]}}, [], "'task.goal[2]' = 0.3 is inside the table"),
    ("NaN success radius", {"task": {"success_radius": NAN}}, [], "'task.success_radius'"),
    ("mass range reversed", {"randomization": {"mass": [1.0, 0.2]}}, [], "'randomization.mass'"),
    ("friction out of range", {"randomization": {"friction": [0.5, 5.0]}}, [], "'randomization.friction[1]'"),
    ("robots too close to the table", {"robots": {"standoff": 0.1}}, [], "'robots.standoff'"),
    ("old observation noise key (now sensors.motion_capture)", {"observation": {"object_position_noise": 0.01}}, [],
     "unknown scenario key 'observation.object_position_noise'"),
    ("unknown sensor", {"sensors": {"lidar": {}}}, [],
     "unknown scenario key 'sensors.lidar'; allowed in [sensors]: force, motion_capture"),
    ("sensor not a table", {"sensors": {"force": 60.0}}, [], "'sensors.force' must be a table, got 60.0"),
    ("sensor switch not a boolean", {"sensors": {"force": {"enabled": "yes"}}}, [],
     "'sensors.force.enabled' must be a boolean"),
    ("force sensor rate zero", {"sensors": {"force": {"rate": 0.0}}}, [],
     "'sensors.force.rate' = 0.0 is out of range: allowed (0.0, 10000.0]"),
    ("negative force noise", {"sensors": {"force": {"enabled": True, "noise": -0.1}}}, [],
     "'sensors.force.noise' = -0.1 is out of range: allowed [0.0, 10.0]"),
    ("NaN force bias", {"sensors": {"force": {"bias": NAN}}}, [], "'sensors.force.bias' must be a finite number"),
    ("motion capture faster than the physics", {"sensors": {"motion_capture": {"rate": 1000.0}}}, [],
     "'sensors.motion_capture.rate' = 1000 Hz is above the physics rate: allowed (0, 200] Hz"),
    ("motion capture latency over a second", {"sensors": {"motion_capture": {"latency": 1.5}}}, [],
     "'sensors.motion_capture.latency' = 1.5 is out of range: allowed [0.0, 1.0]"),
    ("orientation noise out of range", {"sensors": {"motion_capture": {"orientation_noise": 3.0}}}, [],
     "'sensors.motion_capture.orientation_noise' = 3.0 is out of range: allowed [0.0, 0.5]"),
    ("typo in a motion capture key", {"sensors": {"motion_capture": {"position_nosie": 0.001}}}, [],
     "unknown scenario key 'sensors.motion_capture.position_nosie'"),
    ("servo gain factor out of range", {"randomization": {"servo_kp": [0.1, 1.0]}}, [],
     "'randomization.servo_kp[0]' = 0.1 is out of range: allowed [0.25, 4.0]"),
    ("servo damping range reversed", {"randomization": {"servo_kv": [1.2, 0.8]}}, [],
     "'randomization.servo_kv' = [1.2, 0.8] must have low <= high"),
    ("joint damping not a range", {"randomization": {"joint_damping": 1.2}}, [],
     "'randomization.joint_damping' must be a list of 2 numbers"),
    ("reward lift steps zero", {"rewards": {"lift_steps": 0}}, [], "'rewards.lift_steps'"),
    ("NaN reward weight", {"rewards": {"track": NAN}}, [], "'rewards.track'"),
    ("unknown object", {"objects": {"names": ["bar", "teapot"]}}, [], "'teapot'"),
    ("no objects", {"objects": {"names": []}}, [], "'objects.names'"),
    ("inline object shadows the catalog",
     {"objects": {"inline": {"bar": _inline(size=[50.0, 0.04, 0.04])}}}, [], "'objects.inline.bar' shadows"),
    ("override of no catalog object",
     {"objects": {"inline": {"wedge": _inline(override=True)}}}, [], "'objects.inline.wedge.override'"),
    ("inline grasp point outside", {"objects": {"inline": {"stub": _inline(grasp_x=0.45)}}}, [],
     "'objects.inline.stub': catalog object 'stub', field 'grasp_points': grasp_points[1]"),
    ("inline wider than the gripper", {"objects": {"inline": {"wide": _inline(size=[0.6, 0.2, 0.04])}}}, [],
     "wide along y between the pads"),
    ("inline pads into the table", {"objects": {"inline": {"low": _inline(grasp_z=-0.01)}}}, [],
     "above the object's lowest point"),
    ("missing catalog file", {"objects": {"catalog": "no_such_catalog.toml"}}, [],
     "'objects.catalog' = 'no_such_catalog.toml': no file"),
    ("NaN inside a safety filter list",
     {"safety_filter": {"options": {"max_acceleration": [0.5, 0.5, NAN, 2.5, 3.0]}}}, [],
     "'safety_filter.options.max_acceleration[2]'"),
    ("NaN for a safety filter list", {"safety_filter": {"options": {"max_acceleration": NAN}}}, [],
     "'safety_filter.options.max_acceleration' must be a list of numbers"),
    ("safety filter list too short", {"safety_filter": {"options": {"max_acceleration": [0.5, 0.5, 0.4]}}}, [],
     "'safety_filter.options.max_acceleration' = [0.5, 0.5, 0.4] has 3 entries"),
    ("safety filter option of the wrong type", {"safety_filter": {"options": {"joint_weight": "heavy"}}}, [],
     "'safety_filter.options.joint_weight' must be a number or a list of numbers"),
    ("unknown safety filter option", {"safety_filter": {"options": {"max_accel": 1.0}}}, [],
     "'safety_filter.options.max_accel'"),
    ("safety filter gain out of range", {"safety_filter": {"options": {"position_gain": 2.0}}}, [],
     "'safety_filter.options.position_gain'"),
    ("unknown safety filter solver", {"safety_filter": {"solver": "cplex"}}, [], "'safety_filter.solver'"),
    ("safety filter switch not a boolean", {"safety_filter": {"enabled": "yes"}}, [], "'safety_filter.enabled'"),
    ("disabled chain with an unknown key", {"command_filters": {"chain": {"smoothing": {}}}}, [],
     "'command_filters.chain': unknown command filter config key 'smoothing'"),
    ("latency of 1e9 s", {"command_filters": {"chain": {"latency": {"delay": 1e9}}}}, [],
     "'command_filters.chain.latency.delay' = 1e+09 s: allowed [0, 1] s"),
    ("delay plus jitter over a second", {"command_filters": {"chain": {"latency": {"delay": 0.6, "jitter": 0.5}}}},
     [], "'command_filters.chain.latency.delay' + 'jitter' = 1.1 s"),
    ("old latency_steps key", {"command_filters": {"chain": {"latency": {"latency_steps": 2}}}}, [],
     "unknown key 'latency.latency_steps'"),
    ("drop probability of one", {"command_filters": {"chain": {"latency": {"delay": 0.1, "drop_probability": 1.0}}}},
     [], "drop_probability must be in [0, 1)"),
    ("stop zone beyond its slow-down zone",
     {"command_filters": {"zones": {"table": {"slow": 0.1, "stop": 0.3}}}}, [],
     "'command_filters.zones.table.stop' = 0.3 is beyond its slow-down zone"),
    ("unknown zone", {"command_filters": {"zones": {"wall": {"slow": 0.1, "stop": 0.0}}}}, [],
     "unknown scenario key 'command_filters.zones.wall'"),
    ("closed loop misspelt", {"command_filters": {"chain": {"feedback": "closedloop"}}}, [],
     "'feedback' must be one of open_loop, closed_loop"),
    ("deadband above the saturation", {"command_filters": {"chain": {"deadband": {"deadband": 0.5}}}}, [],
     "'command_filters.chain.deadband.deadband' = 0.5"),
    ("deadband above an actuator's limit",
     {"command_filters": {"chain": {"saturation": {"max_velocity": 10.0},
                                    "deadband": {"deadband": [0.0, 0.0, 0.0, 0.0, 2.0]}}}}, [],
     "'command_filters.chain.deadband.deadband[4]' = 2"),
    ("typo in a controller option", {"controller": {"options": {"gian": 3.0}}}, [], "'controller.options.gian'"),
    ("controller option out of range", {"controller": {"options": {"gain": 3.0}}}, [], "'controller.options.gain'"),
    ("options for an unknown controller", {"controller": {"options_for": {"mpcc": {"horizon": 8}}}}, [],
     "'controller.options_for.mpcc'"),
    ("bad option of a controller not run", {"controller": {"options_for": {"mpc": {"horizon": 0}}}}, [],
     "'controller.options_for.mpc.horizon'"),
    ("NaN option of another controller", {"controller": {"options_for": {"random": {"smoothing": NAN}}}}, [],
     "'controller.options_for.random.smoothing'"),
    ("oracle option out of range", {"controller": {"options_for": {"oracle": {"grip_safety": 0.5}}}}, [],
     "'controller.options_for.oracle.grip_safety' = 0.5"),
    ("unknown scenario controller", {"controller": {"name": "teleop", "options": {}}}, [], "'controller.name'"),
    ("results dir climbing out", {"output": {"results_dir": "results/../../outside"}}, [],
     "'output.results_dir' = 'results/../../outside' leaves the working directory"),
    ("unwritable results dir", {"output": {"results_dir": "/proc/hybrid_transport_results"}}, [],
     "'output.results_dir' = '/proc/hybrid_transport_results': cannot write"),
    ("negative video episodes", {"output": {"video_episodes": -1}}, [], "'output.video_episodes'"),
    ("--trials zero", {}, ["--trials", "0"], "argument --trials: 0 is out of range"),
    ("--trials beyond the limit", {}, ["--trials", "1000000"], "argument --trials: 1000000 is out of range"),
    ("--controller unknown", {}, ["--controller", "teleop"], "'--controller' names 'teleop'"),
    ("--out climbing out", {}, ["--out", "../outside"], "'--out' = '../outside' leaves the working directory"),
    ("--checkpoint missing", {}, ["--controller", "policy", "--checkpoint", "missing.pt"], "missing.pt does not exist"),
    ("policy without a checkpoint", {}, ["--controller", "policy"], "needs the option 'checkpoint'"),
]

#: compare: every controller is checked before the first one runs
COMPARE_CASES = [
    ("compare: a later controller unknown", {}, ["--controllers", "scripted,teleop"], "'--controllers' names 'teleop'"),
    ("compare: a later controller's option", {"controller": {"options_for": {"random": {"smoothing": 5.0}}}},
     ["--controllers", "scripted,random"], "'controller.options_for.random.smoothing' = 5.0"),
    ("compare: a later policy without checkpoint", {}, ["--controllers", "scripted,policy"],
     "needs the option 'checkpoint'"),
    ("compare: no controller named", {}, ["--controllers", ","], "'--controllers' = ','"),
]


def _merge(base: dict, patch: dict) -> dict:
    merged = copy.deepcopy(base)
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict) and key not in ("inline", "options_for"):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"


def _toml_key(key: str) -> str:
    """A bare key where TOML allows one, else a quoted one."""
    return key if key.replace("_", "a").replace("-", "a").isalnum() and key.isascii() else json.dumps(key)


def write_scenario(path: Path, document: dict) -> Path:
    """``document`` as a TOML file: top-level values, then one [table] per section (inline tables inside)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in document.items() if not isinstance(v, dict)]
    for section, table in document.items():
        if isinstance(table, dict):
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass
class Workdir:
    path: Path
    #: the arguments of every environment construction attempted
    built: list


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """An empty working directory, and an environment constructor that fails the test if it is reached."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    built = []

    def no_environment(self, *args, **kwargs):
        built.append(args)
        raise AssertionError("an environment was built before the inputs were checked")

    monkeypatch.setattr(hybrid_transport.task.env.TransportEnv, "__init__", no_environment)
    return Workdir(work, built)


def _files(root: Path) -> set[Path]:
    return {p.relative_to(root) for p in root.rglob("*")}


def _refused(workdir: Workdir, capsys, command: list[str], fragment: str, scenario: Path | None) -> str:
    before = _files(workdir.path.parent)
    assert main(command) == 2
    captured = capsys.readouterr()
    message = captured.err.strip()
    assert message.startswith("error: ") and "\n" not in message, captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert fragment in message, message
    if scenario is not None and not fragment.startswith(("'--", "argument --")):  # a command-line value
        assert str(scenario) in message, message
    assert workdir.built == [], "an environment was built"
    assert _files(workdir.path.parent) == before, "a file was written"
    return message


@pytest.mark.parametrize("case, patch, extra, fragment", CASES, ids=[c[0] for c in CASES])
def test_malformed_input_is_refused_before_anything_runs(workdir, capsys, case, patch, extra, fragment):
    scenario = write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch))
    _refused(workdir, capsys, ["run", str(scenario), *extra], fragment, scenario)


@pytest.mark.parametrize("case, patch, extra, fragment", COMPARE_CASES, ids=[c[0] for c in COMPARE_CASES])
def test_compare_checks_every_controller_before_the_first_runs(workdir, capsys, case, patch, extra, fragment):
    scenario = write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch))
    _refused(workdir, capsys, ["compare", str(scenario), *extra], fragment, scenario)


def test_train_and_evaluate_check_their_command_line(workdir, capsys):
    scenario = write_scenario(workdir.path / "scenario.toml", BASE)
    experiment = workdir.path / "experiment.toml"
    experiment.write_text(f'name = "e"\nscenario = "{scenario}"\nmethods = ["mappo_wo_pi"]\nseeds = [0]\n')
    _refused(workdir, capsys, ["train", str(experiment), "--set", "budget.steps=0"],
             "experiment key 'budget.steps' = 0 is out of range", None)
    _refused(workdir, capsys, ["train", str(experiment), "--set", "budget.num_envs=100000"],
             "'budget.num_envs' = 100000", None)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "run_folder", "--trials", "0"],
             "argument --trials: 0 is out of range", None)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "run_folder", "--out", "../x"],
             "'--out' = '../x' leaves the working directory", None)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "run_folder", "--seed", "-1"],
             "argument --seed: -1 is out of range", None)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "missing.pt", "--out", "results/eval"],
             "option '--checkpoint' = 'missing.pt': checkpoint missing.pt does not exist", None)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "run_folder", "--privilege", "half"],
             "argument --privilege: invalid choice: 'half'", None)
    _refused(workdir, capsys, ["train", str(experiment), "--out", "../runs"],
             "'--out' = '../runs' leaves the working directory", None)


def test_demo_checks_its_command_line(workdir, capsys):
    _refused(workdir, capsys, ["demo", "--object", "teapot"], "'--object' = 'teapot' is not a catalog object", None)
    _refused(workdir, capsys, ["demo", "--seconds", "nan"], "argument --seconds: nan is out of range", None)
    _refused(workdir, capsys, ["demo", "--seed", "-3"], "argument --seed: -3 is out of range", None)
    _refused(workdir, capsys, ["demo", "--out", "../demo"], "'--out' = '../demo' leaves the working directory", None)


def test_a_failed_probe_leaves_no_directory_behind(workdir, monkeypatch):
    import tempfile

    from hybrid_transport.config.schema import InputError
    from hybrid_transport.output_dir import prepare_output_dir

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)
    with pytest.raises(InputError, match="'--out' = 'a/b/c': cannot write to .*Permission denied"):
        prepare_output_dir("a/b/c", "option '--out'")
    assert list(workdir.path.iterdir()) == []


def test_there_are_at_least_thirty_cases():
    assert len(CASES) + len(COMPARE_CASES) >= 30


def test_unreadable_scenario_files_are_refused(workdir, capsys):
    broken = workdir.path / "broken.toml"
    broken.write_text("[sim\nnum_envs = 2\n")
    _refused(workdir, capsys, ["run", str(broken)], "not valid TOML", broken)
    _refused(workdir, capsys, ["run", str(workdir.path / "absent.toml")], "does not exist", None)


def test_an_object_of_another_catalog_file_is_held_to_the_grasp_rules(workdir, capsys):
    catalog = workdir.path / "objects.toml"
    catalog.write_text('[objects.stub]\nsplit = "seen"\ngrasp_points = [[-0.25, 0, 0.008], [0.45, 0, 0.008]]\n'
                       'pieces = [{ type = "box", size = [0.6, 0.04, 0.04] }]\n')
    patch = {"objects": {"catalog": str(catalog), "names": ["stub"]}}
    scenario = write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch))
    message = _refused(workdir, capsys, ["run", str(scenario)], "'objects.catalog': catalog " + str(catalog), scenario)
    assert "grasp_points[1] = [0.45, 0.0, 0.008] is outside the object" in message


def test_the_base_scenario_passes_and_the_run_says_where_it_writes(workdir, capsys):
    """The cases above fail for their own fault: the base reaches the first environment, results dir ready."""
    scenario = write_scenario(workdir.path / "scenario.toml", BASE)
    with pytest.raises(AssertionError, match="an environment was built"):
        main(["run", str(scenario)])
    out = workdir.path / "results" / "validation"
    assert out.is_dir() and list(out.iterdir()) == []
    assert f"writing results to {out}" in capsys.readouterr().err


def test_an_absolute_results_dir_outside_the_working_directory_is_allowed(workdir, capsys):
    target = workdir.path.parent / "elsewhere"
    scenario = write_scenario(workdir.path / "scenario.toml", _merge(BASE, {"output": {"results_dir": str(target)}}))
    with pytest.raises(AssertionError, match="an environment was built"):
        main(["run", str(scenario)])
    assert target.is_dir()
    assert f"writing results to {target}" in capsys.readouterr().err


def test_an_inline_object_replaces_a_catalog_one_only_with_override(workdir):
    patch = {"objects": {"inline": {"bar": _inline(size=[0.5, 0.04, 0.04], override=True)}}}
    scenario = load_scenario(write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch)))
    assert scenario.catalog["bar"].extents()[0] == pytest.approx(0.5)


@pytest.mark.parametrize("path", sorted(scenarios_dir().glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_pass_every_check(path):
    scenario = load_scenario(path)
    check_controller_section(scenario.controller)
    assert scenario.sim.threads <= cpu_count()


def test_machine_bounds_follow_this_machine(workdir):
    """The limits are this machine's: exactly at them a scenario loads, one beyond it is refused."""
    from hybrid_transport.config.schema import ScenarioError

    def load(**sim) -> None:
        load_scenario(write_scenario(workdir.path / "scenario.toml", _merge(BASE, {"sim": sim})))

    load(num_envs=max_envs(), threads=cpu_count())
    with pytest.raises(ScenarioError, match=f"allowed \\[1, {max_envs()}\\]"):
        load(num_envs=max_envs() + 1)
    with pytest.raises(ScenarioError, match=f"this machine's {cpu_count()} CPUs"):
        load(threads=cpu_count() + 1)
    load_scenario(write_scenario(workdir.path / "scenario.toml", _merge(BASE, {"evaluation": {"trials": MAX_TRIALS}})))


# --- issue 38, part 1: every exception a parser, a path or a checkpoint loader raises on bad input is one line ---

EXPERIMENT = 'name = "e"\nscenario = "{scenario}"\nmethods = ["mappo_wo_pi"]\nseeds = [0]\n'


def _scenario_text(work: Path, patch: dict | None = None) -> Path:
    return write_scenario(work / "scenario.toml", _merge(BASE, patch or {}))


def _experiment(work: Path, text: str = EXPERIMENT) -> Path:
    scenario = _scenario_text(work)
    path = work / "experiment.toml"
    path.write_text(text.format(scenario=scenario))
    return path


def _checkpoint(work: Path, kind: str) -> Path:
    """A checkpoint file that is not a usable policy: ``text``, ``object`` (a non-tensor object), ``truncated`` or
    ``other_method`` (weights of a privileged actor under a blind actor's spec)."""
    import pathlib

    import torch

    from learning.dereco.methods import actor_from_spec
    from learning.runs.checkpoints import CHECKPOINT_FORMAT, save_checkpoint

    path = work / f"{kind}.pt"
    if kind == "text":
        path.write_text("not a checkpoint\n")
    elif kind == "object":
        torch.save({"format": CHECKPOINT_FORMAT, "actor": pathlib.PurePosixPath("code")}, path)
    else:
        spec = {"obs_dim": 27, "priv_dim": 8, "act_dim": 6, "uses_priv": True, "recurrent": False}
        state = {"method": "mappo_w_pi", "stage": "mappo", "actor": actor_from_spec(spec).state_dict(),
                 "actor_spec": {**spec, "uses_priv": False}, "one_hot_shapes": ["bar", "cylinder", "board"],
                 "priv_dim": 8, "training_seed_ranges": [[10**9, 10**9 + 100]]}
        save_checkpoint(path, state)
        if kind == "truncated":
            path.write_bytes(path.read_bytes()[:300])
    return path


def _deep(work: Path, opening: str, closing: str, depth: int) -> Path:
    path = _scenario_text(work)
    path.write_text(f"x = {opening * depth}1{closing * depth}\n" + path.read_text())
    return path


def _replace(work: Path, old: str, new: str, patch: dict | None = None) -> Path:
    path = _scenario_text(work, patch)
    path.write_bytes(path.read_bytes().replace(old.encode(), new.encode() if isinstance(new, str) else new))
    return path


def _catalog_scenario(work: Path, catalog: Path) -> Path:
    return _scenario_text(work, {"objects": {"catalog": str(catalog), "names": ["bar"]}})


def _non_utf8_catalog(work: Path) -> Path:
    catalog = work / "objects.toml"
    catalog.write_bytes(b'[objects.x]\nsplit = "\xff"\n')
    return _catalog_scenario(work, catalog)


def _directory_catalog(work: Path) -> Path:
    (work / "catalog_dir").mkdir()
    return _catalog_scenario(work, work / "catalog_dir")


def _evaluate(kind: str):
    return lambda work: ["evaluate", str(_scenario_text(work)), "--checkpoint", str(_checkpoint(work, kind))]


def _train(*extra: str, text: str = EXPERIMENT):
    return lambda work: ["train", str(_experiment(work, text)), *extra]


def _sweep(*extra: str):
    return lambda work: ["sweep", str(_experiment(work)), "--controllers", "", *extra]


def _existing_file(work: Path) -> list[str]:
    (work / "taken").write_text("a file\n")
    return ["train", str(_experiment(work)), "--out", "taken"]


# (case id, builder: working directory -> command line (files it writes are inputs), text the message must hold)
HARDENING_CASES = [
    ("5000-deep array", lambda w: ["run", str(_deep(w, "[", "]", 5000))], "nested too deep to parse"),
    ("3000-deep inline table", lambda w: ["run", str(_deep(w, "{a = ", "}", 3000))], "nested too deep to parse"),
    ("40-deep array", lambda w: ["run", str(_deep(w, "[", "]", 40))], "nested deeper than 32 levels"),
    ("5000-deep --set", _train("--set", "mappo.actor_lr=" + "[" * 5000 + "]" * 5000),
     "override 'mappo.actor_lr': the value nests arrays or tables too deep"),
    ("401-digit episode_seconds", lambda w: ["run", str(_replace(w, "episode_seconds = 2.0",
                                                                 "episode_seconds = 1" + "0" * 400))],
     "an integer of 401 digits is out of range: allowed [-2**63, 2**63 - 1]"),
    ("401-digit --set", _train("--set", "mappo.actor_lr=1" + "0" * 400),
     "override 'mappo.actor_lr': an integer of 401 digits is out of range"),
    ("NUL in results_dir", lambda w: ["run", str(_replace(w, "results/validation", "results/a\\u0000b"))],
     "holds a NUL byte"),
    ("NUL in an experiment name", _train(text=EXPERIMENT.replace('"e"', '"e\\u0000x"')), "holds a NUL byte"),
    ("NUL in --out", _train("--out", "runs/a\0b"), "'--out' = 'runs/a\\x00b' holds a NUL byte"),
    ("scenario not UTF-8", lambda w: ["run", str(_replace(w, '"validation"', b'"\xff\xfe"'))],
     "not valid TOML: not UTF-8 text (byte 0xff"),
    ("catalog not UTF-8", lambda w: ["run", str(_non_utf8_catalog(w))], "not valid TOML: not UTF-8 text"),
    ("catalog a directory", lambda w: ["run", str(_directory_catalog(w))], "'objects.catalog' = "),
    ("scenario a directory", lambda w: ["run", str(w)], "is not a regular file"),
    ("checkpoint a text file", _evaluate("text"), "text.pt: not a torch zip archive"),
    ("checkpoint holding a non-tensor object", _evaluate("object"),
     "object.pt: it holds objects other than tensors and plain data"),
    ("checkpoint truncated", _evaluate("truncated"), "truncated.pt: not a torch zip archive"),
    ("checkpoint of another method", _evaluate("other_method"),
     "other_method.pt: the checkpoint's actor weights do not fit its actor_spec"),
    ("train --out an existing file", _existing_file, "'--out' = 'taken': "),
    ("train --out unwritable", _train("--out", "/proc/hybrid_transport_run"), "'--out' = '/proc/hybrid_transport_run'"),
    ("train --out empty", _train("--out", ""), "'--out' is empty"),
    ("sweep --num-cpus 0", _sweep("--num-cpus", "0"), "argument --num-cpus: 0 is out of range: allowed [1, 1024]"),
    ("sweep --cpus-per-run -1", _sweep("--cpus-per-run", "-1"), "argument --cpus-per-run: -1 is out of range"),
    ("sweep --cpus-per-run above --num-cpus", _sweep("--num-cpus", "1", "--cpus-per-run", "2"),
     "'--cpus-per-run' = 2: a run would not fit the embedded Ray's 1 CPUs"),
    ("sweep --out empty", _sweep("--out", ""), "'--out' is empty"),
    ("bench mpc --solves 0", lambda w: ["bench", "mpc", "--solves", "0"], "argument --solves: 0 is out of range"),
    ("bench mpc --horizon -3", lambda w: ["bench", "mpc", "--horizon", "-3"], "argument --horizon: -3 is out of range"),
    ("bench env --num-envs 0", lambda w: ["bench", "env", "--num-envs", "0"], "argument --num-envs: 0 is out of range"),
    ("bench mpc --solves not a number", lambda w: ["bench", "mpc", "--solves", "many"], "'many' is not an integer"),
    ("an unknown option", lambda w: ["run", "scenario.toml", "--colour", "red"], "unrecognized arguments: --colour"),
]


@pytest.mark.parametrize("case, build, fragment", HARDENING_CASES, ids=[c[0] for c in HARDENING_CASES])
def test_every_bad_input_is_one_line_and_exit_status_two(workdir, capsys, case, build, fragment):
    command = build(workdir.path)
    _refused(workdir, capsys, command, fragment, None)


def test_a_checkpoint_error_never_suggests_unsafe_loading(workdir):
    from learning.runs.checkpoints import load_checkpoint

    for kind in ("text", "object", "truncated"):
        with pytest.raises(ValueError) as error:
            load_checkpoint(_checkpoint(workdir.path, kind))
        assert "weights_only" not in str(error.value) and "expected a hybrid_transport checkpoint" in str(error.value)


# --- issue 38, part 2: physically absurd inputs are refused, naming the key and what is allowed ---

def _polygon(points: list) -> dict:
    return _inline(size=None) | {"pieces": [{"type": "polygon_prism", "length": 0.6, "points": points}]}


#: two 0.25 m bars 0.3 m apart along x, each holding one grasp point
_APART = {"split": "unseen", "grasp_points": [[-0.3, 0.0, 0.008], [0.3, 0.0, 0.008]],
          "pieces": [{"type": "box", "size": [0.15, 0.04, 0.04], "pos": [-0.3, 0.0, 0.0]},
                     {"type": "box", "size": [0.15, 0.04, 0.04], "pos": [0.3, 0.0, 0.0]}]}
#: the same bars end to end: touching boxes are one object
_TOUCHING = {**_APART, "pieces": [{"type": "box", "size": [0.3, 0.04, 0.04], "pos": [-0.15, 0.0, 0.0]},
                                  {"type": "box", "size": [0.3, 0.04, 0.04], "pos": [0.15, 0.0, 0.0]}]}
#: a pentagram's points in drawing order: every turn the same way, twice round
_STAR = [[0.03 * math.cos(math.pi / 2 + 4 * math.pi * k / 5), 0.03 * math.sin(math.pi / 2 + 4 * math.pi * k / 5)]
         for k in range(5)]

PLAUSIBILITY_CASES = [
    ("self-intersecting polygon", {"objects": {"inline": {"star": _polygon(_STAR)}}},
     "'objects.inline.star': catalog object 'star', field 'pieces[0].points': must form a convex, simple polygon"),
    ("pieces 0.3 m apart", {"objects": {"inline": {"apart": _APART}}},
     "field 'pieces': pieces [1] touch no other piece of the object"),
    ("a 1e-9 m sheet", {"objects": {"inline": {"sheet": _inline(size=[0.6, 0.04, 1e-9])}}},
     "field 'pieces[0]': is 1e-09 m thick: allowed at least 0.01 m"),
    ("a 1000 m box", {"objects": {"inline": {"huge": _inline(size=[1000.0, 0.04, 0.04])}}},
     "the object is 1e+03 m long along x: allowed at most 1.1 m"),
    ("a 0.6 m tall object", {"objects": {"inline": {"tall": _inline(size=[0.6, 0.04, 0.6], grasp_z=-0.27)}}},
     "m tall along z: allowed at most 0.5 m"),
    ("mass of 1e-12 kg", {"randomization": {"mass": [1e-12, 1e-12]}}, [],
     "'randomization.mass[0]' = 1e-12 is out of range: allowed [0.05, 1.2]"),
    ("mass above the payload", {"randomization": {"mass": [0.2, 2.0]}}, [], "'randomization.mass[1]' = 2.0"),
    ("episode shorter than a control period", {"task": {"episode_seconds": 0.01}},
     "'task.episode_seconds' = 0.01 is 0 control periods of 0.05 s: allowed at least 5 (0.25 s), the time to "
     "raise the object by task.lift_height = 0.05 m"),
    ("a million substeps", {"sim": {"timestep": 1e-6, "control_period": 1.0}},
     "is 1000000 physics steps of 'sim.timestep' = 1e-06: allowed at most 100 per control period"),
    ("an object named twice", {"objects": {"names": ["bar", "bar"]}},
     "'objects.names' names 'bar' twice: allowed each object once"),
    ("200,000 object names", {"objects": {"names": ["bar"] * 200_000}},
     "'objects.names' lists 200000 objects: allowed at most 64"),
    ("a terminal escape in an object name",
     {"objects": {"names": ["\x1b[31mred"], "inline": {"\x1b[31mred": _inline()}}},
     "catalog object name = '\\x1b[31mred': allowed a non-empty printable name"),
    ("a NUL in the scenario name", {"name": "a\x00b"}, "holds a NUL byte"),
    ("an escape in the scenario name", {"name": "a\x1bb"}, "scenario key 'name' = 'a\\x1bb': allowed a non-empty"),
    ("--out empty", {}, "'--out' is empty"),
]
PLAUSIBILITY_CASES = [(c[0], c[1], c[-1]) for c in PLAUSIBILITY_CASES]


@pytest.mark.parametrize("case, patch, fragment", PLAUSIBILITY_CASES, ids=[c[0] for c in PLAUSIBILITY_CASES])
def test_physically_absurd_inputs_are_refused(workdir, capsys, case, patch, fragment):
    scenario = write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch))
    extra = ["--out", ""] if case == "--out empty" else []
    _refused(workdir, capsys, ["run", str(scenario), *extra], fragment, scenario)


def test_touching_pieces_and_the_shipped_objects_are_one_object(workdir):
    patch = {"objects": {"names": ["touching"], "inline": {"touching": _TOUCHING}}}
    scenario = load_scenario(write_scenario(workdir.path / "scenario.toml", _merge(BASE, patch)))
    assert len(scenario.catalog["touching"].pieces) == 2


def test_evaluate_refuses_an_empty_out(workdir, capsys):
    scenario = write_scenario(workdir.path / "scenario.toml", BASE)
    _refused(workdir, capsys, ["evaluate", str(scenario), "--checkpoint", "run_folder", "--out", ""],
             "'--out' is empty", None)


# --- issue 38, part 3: every file an experiment names is checked before the run folder is touched ---

def _dereco_experiment(work: Path, init_from: Path | str) -> Path:
    return _experiment(work, EXPERIMENT.replace('"mappo_wo_pi"', '"dereco"') + f'[stage1]\ninit_from = "{init_from}"\n')


@pytest.mark.parametrize("teacher, fragment", [
    ("missing", "experiment key 'stage1.init_from' = '{path}': no file"),
    ("text", "experiment key 'stage1.init_from' = '{path}': checkpoint {path}: not a torch zip archive"),
    ("other_method", "experiment key 'stage1.init_from' = '{path}': {path} is a 'mappo' checkpoint: expected a "
                     "stage-1 checkpoint with its trainer"),
], ids=["missing", "not a checkpoint", "not a stage-1 checkpoint"])
def test_a_bad_init_from_is_refused_before_the_run_folder_is_touched(workdir, capsys, teacher, fragment):
    path = workdir.path / "missing.pt" if teacher == "missing" else _checkpoint(workdir.path, teacher)
    experiment = _dereco_experiment(workdir.path, path)
    for command in (["train", str(experiment)], ["sweep", str(experiment), "--controllers", ""]):
        _refused(workdir, capsys, command, fragment.format(path=path), None)
    assert not (workdir.path / "runs").exists()
