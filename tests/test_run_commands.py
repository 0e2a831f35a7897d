"""``run`` and ``compare`` on a tiny scenario write JSON of the documented shape."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_transport.cli.main import main
from hybrid_transport.provenance import file_sha256

TINY = Path(__file__).parent / "data" / "tiny.toml"


def _check_controller_block(block: dict, objects: set[str]) -> None:
    assert set(block["objects"]) == objects
    for entry in block["objects"].values():
        assert entry["trials"] == 2
        assert 0.0 <= entry["success_rate"] <= 1.0
        assert set(entry["failures"]) == {"grasp_lift", "drop", "transport"}
        assert abs(entry["success_rate"] + sum(entry["failures"].values()) - 1.0) < 1e-9
        assert entry["final_error_m"] >= 0.0
    assert "seen_avg" in block and "unseen_avg" in block


def test_run_writes_results_json_and_plot(tmp_path, capsys, monkeypatch):
    argv = ["run", str(TINY), "--trials", "2", "--out", str(tmp_path), "--json"]
    monkeypatch.setattr("sys.argv", ["/venv/bin/hybrid-transport", *argv])
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / "results.json").read_text())
    assert printed == written
    assert written["scenario"] == "tiny"
    assert written["provenance"]["scenario"] == {"path": "tests/data/tiny.toml", "sha256": file_sha256(TINY)}
    assert written["provenance"]["command"] == ["hybrid-transport", *argv]
    assert {key: written["controllers"]["scripted"][key] for key in ("controller", "safety_filter", "label")} == {
        "controller": "scripted", "safety_filter": True, "label": "scripted"}
    _check_controller_block(written["controllers"]["scripted"], {"bar", "hexagon"})
    assert written["controllers"]["scripted"]["objects"]["bar"]["success_rate"] == 1.0
    assert (tmp_path / "results.png").stat().st_size > 10_000


def test_compare_pairs_controllers_and_safety_filter(tmp_path, capsys):
    args = ["compare", str(TINY), "--controllers", "scripted,random", "--trials", "2", "--out", str(tmp_path), "--json"]
    assert main(args) == 0
    results = json.loads(capsys.readouterr().out)
    assert {key: block["label"] for key, block in results["controllers"].items()} == {
        "scripted": "scripted", "scripted:filter_off": "scripted (filter off)",
        "random": "random", "random:filter_off": "random (filter off)"}
    for block in results["controllers"].values():
        _check_controller_block(block, {"bar", "hexagon"})
    # The random controller drives joints into their limits only without the safety filter.
    assert results["controllers"]["random"]["limit_violations_per_episode"] == 0.0
    assert results["controllers"]["random:filter_off"]["limit_violations_per_episode"] > 0.0


def test_malformed_scenario_is_refused_before_running(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.read_text().replace("num_envs = 4", "num_envs = -4"))
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "sim.num_envs" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_compare_on_the_real_robot_scenario_reports_success_and_final_error_mean_and_std_per_object(
    tmp_path, monkeypatch, capsys
):
    """The real-robot scenario (sensor models, servo variation and the deployment chain on), shortened to 1 s
    episodes: two episodes per object and controller, Table II's columns in the JSON and the printed table."""
    from conftest import shortened_scenario_text

    monkeypatch.chdir(tmp_path)
    scenario = tmp_path / "real_robot.toml"
    scenario.write_text(shortened_scenario_text("real_robot.toml"))
    args = ["compare", str(scenario), "--controllers", "oracle,scripted", "--filter-on-only", "--trials", "2"]
    assert main(args) == 0
    table = capsys.readouterr().out
    results = json.loads((tmp_path / "results" / "real_robot" / "results.json").read_text())
    assert set(results["controllers"]) == {"oracle", "scripted"}
    rows = {tuple(row.split()[:2]): row.split()[2:] for row in table.splitlines()[2:]}
    for name, block in results["controllers"].items():
        assert set(block["objects"]) == {"real_board", "frame"} and block["real_avg"] is not None
        for obj, entry in block["objects"].items():
            errors = [episode["final_error_m"] for episode in entry["episodes"]]
            assert entry["trials"] == 2 and entry["successes"] == round(2 * entry["success_rate"])
            assert entry["final_error_m"] == pytest.approx(np.mean(errors))
            assert entry["final_error_std_m"] == pytest.approx(np.std(errors)) and entry["final_error_std_m"] > 0.0
            # controller, object, successes/trials, success, grasp, drop, transport, error mean +- sd, ...
            printed = rows[(name, obj)]
            assert printed[0] == f"{entry['successes']}/2"
            assert printed[5:8] == [f"{entry['final_error_m']:.3f}", "+-", f"{entry['final_error_std_m']:.3f}"]
        assert rows[(name, "real")][1] == f"{block['real_avg']:.2f}"


def test_no_command_filters_switches_the_chain_and_zones_off_and_keeps_the_sensors(tmp_path, monkeypatch, capsys):
    """``--no-command-filters``: the environment has no chain and no zone monitor, the sensors and the safety
    filter stay, and the results say so; the file's own run keeps its chain."""
    from conftest import shortened_scenario_text

    from hybrid_transport.config.scenario import load_scenario, without_command_filters
    from hybrid_transport.task.env import TransportEnv

    scenario_file = tmp_path / "real_robot.toml"
    scenario_file.write_text(shortened_scenario_text("real_robot.toml"))
    scenario = load_scenario(scenario_file)
    off = without_command_filters(scenario)
    assert (off.sensors, off.safety_filter) == (scenario.sensors, scenario.safety_filter)
    env_on, env_off = TransportEnv(scenario, num_envs=1), TransportEnv(off, num_envs=1)
    assert env_on.command_filters is not None and env_on.zone_monitor is not None
    assert env_off.command_filters is None and env_off.zone_monitor is None
    monkeypatch.chdir(tmp_path)
    for flag, expected in (([], True), (["--no-command-filters"], False)):
        args = ["run", str(scenario_file), "--controller", "oracle", "--trials", "1", "--json", *flag]
        assert main(args) == 0
        block = json.loads(capsys.readouterr().out)["controllers"]["oracle"]
        assert block["command_filters"] is expected and block["safety_filter"] is True
