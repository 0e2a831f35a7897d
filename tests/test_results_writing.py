"""Results folders (issue 38, part 4): written atomically as one set, one writer at a time, and no MuJoCo log file
left in the working directory."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

import hybrid_transport.evaluation.episodes as episodes
from hybrid_transport.cli.main import main
from hybrid_transport.config.schema import InputError
from hybrid_transport.results_writing import LOCK_NAME, results_lock, write_together
from tests.test_input_validation import BASE, write_scenario


def _result(successes: int) -> dict:
    """What hybrid_transport.evaluation.episodes.evaluate returns, for one object of two trials."""
    failures = {"grasp_lift": (2 - successes) / 2, "drop": 0.0, "transport": 0.0}
    return {"objects": {"bar": {"successes": successes, "trials": 2, "success_rate": successes / 2,
                                "failures": failures, "final_error_m": 0.01, "final_error_std_m": 0.0,
                                "interventions_per_episode": 0.0, "limit_violations_per_episode": 0.0}}}


def test_two_runs_into_one_results_folder_the_second_is_refused_and_the_first_result_survives_whole(
        tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    scenario = write_scenario(tmp_path / "scenario.toml", BASE)
    started, release = threading.Event(), threading.Event()
    calls = []

    def evaluate(scenario, make, **options):
        calls.append(options)
        if len(calls) == 1:  # the first run holds the folder until the second has tried
            started.set()
            assert release.wait(60)
        return _result(successes=len(calls))

    monkeypatch.setattr(episodes, "evaluate", evaluate)
    with ThreadPoolExecutor(1) as pool:
        first = pool.submit(main, ["run", str(scenario), "--json"])
        assert started.wait(60)
        capsys.readouterr()
        assert main(["run", str(scenario), "--json"]) == 2
        refusal = capsys.readouterr()
        release.set()
        assert first.result(timeout=60) == 0
    out = tmp_path / "results" / "validation"
    message = refusal.err.strip()
    assert message.startswith(f"error: results folder {out} is being written by another run (process ")
    assert "\n" not in message and refusal.out == "" and len(calls) == 1, "the second run did work"
    assert json.loads((out / "results.json").read_text())["controllers"]["scripted"]["objects"]["bar"]["successes"] == 1
    assert sorted(p.name for p in out.iterdir()) == ["results.json", "results.png"]  # no lock, no temporary
    assert main(["run", str(scenario), "--json"]) == 0  # the folder is free again
    assert json.loads((out / "results.json").read_text())["controllers"]["scripted"]["objects"]["bar"]["successes"] == 2


def test_a_failed_write_keeps_the_previous_set_and_leaves_no_temporary(tmp_path):
    write_together(tmp_path, {"results.json": lambda p: p.write_text("old"),
                              "results.png": lambda p: p.write_text("o")})

    def broken_plot(path):
        path.write_bytes(b"\x89PNG half")
        raise RuntimeError("killed while plotting")

    with pytest.raises(RuntimeError, match="killed while plotting"):
        write_together(tmp_path, {"results.json": lambda p: p.write_text("new"), "results.png": broken_plot})
    assert (tmp_path / "results.json").read_text() == "old" and (tmp_path / "results.png").read_text() == "o"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json", "results.png"]
    assert oct((tmp_path / "results.json").stat().st_mode & 0o777) == "0o644"


def test_the_lock_is_refused_while_held_and_free_after(tmp_path):
    with results_lock(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text().strip().isdigit()
        with pytest.raises(InputError, match=f"results folder {tmp_path} is being written by another run"):
            with results_lock(tmp_path):
                pass
    assert not (tmp_path / LOCK_NAME).exists()
    with results_lock(tmp_path):
        pass


def test_a_mujoco_warning_leaves_no_log_file_in_the_working_directory(tmp_path):
    """A NaN velocity makes MuJoCo warn; with the package imported the warning reaches stderr only."""
    code = ("import hybrid_transport, mujoco, numpy as np\n"
            "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=\"0.1\"/>"
            "</body></worldbody></mujoco>')\n"
            "d = mujoco.MjData(m); d.qvel[:] = np.nan; mujoco.mj_step(m, d)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "Nan, Inf or huge value in QVEL" in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_training_run_into_a_held_run_folder_is_refused_before_it_writes(tmp_path, monkeypatch, capsys):
    from tests.test_input_validation import _experiment

    monkeypatch.chdir(tmp_path)
    experiment = _experiment(tmp_path)
    run_dir = tmp_path / "runs" / "held"
    run_dir.mkdir(parents=True)
    with results_lock(run_dir):  # another train, or a sweep's run, is working in it
        assert main(["train", str(experiment), "--out", str(run_dir)]) == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith(f"error: results folder {run_dir} is being written by another run")
    assert "\n" not in message
    assert list(run_dir.iterdir()) == []  # no run.json, no experiment copy
