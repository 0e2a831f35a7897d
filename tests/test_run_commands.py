"""``run`` and ``compare`` on a tiny scenario write JSON of the documented shape."""

from __future__ import annotations

import json
from pathlib import Path

from hybrid_transport.cli import main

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


def test_run_writes_results_json_and_plot(tmp_path, capsys):
    assert main(["run", str(TINY), "--trials", "2", "--out", str(tmp_path), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads((tmp_path / "results.json").read_text())
    assert printed == written
    assert written["scenario"] == "tiny"
    _check_controller_block(written["controllers"]["scripted"], {"bar", "hexagon"})
    assert written["controllers"]["scripted"]["objects"]["bar"]["success_rate"] == 1.0
    assert (tmp_path / "results.png").stat().st_size > 10_000


def test_compare_pairs_controllers_and_safety_filter(tmp_path, capsys):
    args = ["compare", str(TINY), "--controllers", "scripted,random", "--trials", "2", "--out", str(tmp_path), "--json"]
    assert main(args) == 0
    results = json.loads(capsys.readouterr().out)
    names = set(results["controllers"])
    assert names == {"scripted", "scripted (filter off)", "random", "random (filter off)"}
    for block in results["controllers"].values():
        _check_controller_block(block, {"bar", "hexagon"})
    # The random controller drives joints into their limits only without the safety filter.
    assert results["controllers"]["random"]["limit_violations_per_episode"] == 0.0
    assert results["controllers"]["random (filter off)"]["limit_violations_per_episode"] > 0.0


def test_malformed_scenario_is_refused_before_running(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.read_text().replace("num_envs = 4", "num_envs = -4"))
    assert main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    assert "sim.num_envs" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
