"""Sweep bookkeeping and aggregation: finished runs are skipped, locked runs are left alone, statistics are right."""

from __future__ import annotations

import fcntl
import json
import math

import pytest

from learning.experiments.statistics import mean_interval, wilson_interval
from learning.experiments.sweep import (
    LOCK_FILE,
    aggregate_markdown,
    aggregate_sweep,
    execute_run,
    model_based_runs,
    run_progress,
    sweep_runs,
)
from learning.experiments.table1 import method_diagnostics, run_diagnostics, table1_markdown, table1_summary


def _document(split: str, rates: dict[str, float], trials: int = 10) -> dict:
    objects = {name: {"split": split, "success_rate": rate, "trials": trials, "successes": round(rate * trials),
                      "failures": {"grasp_lift": 1.0 - rate, "drop": 0.0, "transport": 0.0}}
               for name, rate in rates.items()}
    return {"controllers": {"policy": {"objects": objects, f"{split}_avg": sum(rates.values()) / len(rates)}}}


def test_mean_interval_against_a_hand_computed_t_interval():
    stat = mean_interval([0.6, 0.8, 1.0])
    # mean 0.8, s = 0.2, t(0.975, 2) = 4.302653, half-width = 4.302653 * 0.2 / sqrt(3)
    assert stat["mean"] == pytest.approx(0.8) and stat["std"] == pytest.approx(0.2)
    assert stat["ci95"] == pytest.approx(4.302653 * 0.2 / math.sqrt(3), rel=1e-5)
    assert mean_interval([0.5])["ci95"] is None


def test_grid_and_bad_grids(tmp_path):
    runs = sweep_runs(["dereco", "mappo_wo_pi"], [0, 1], tmp_path)
    assert [(r.method, r.seed) for r in runs] == [("dereco", 0), ("mappo_wo_pi", 0), ("dereco", 1), ("mappo_wo_pi", 1)]
    assert runs[2].run_dir == tmp_path / "dereco_seed1"
    with pytest.raises(ValueError, match="repeat"):
        sweep_runs(["dereco"], [0, 0], tmp_path)
    with pytest.raises(ValueError, match="at least one"):
        sweep_runs([], [0], tmp_path)


def test_a_finished_run_is_skipped_and_a_locked_one_is_left_alone(tmp_path):
    calls = []

    def run_fn(method, seed, run_dir):
        calls.append((method, seed))
        return {"seen": _document("seen", {"bar": 0.5})}

    run, other = sweep_runs(["m"], [0, 1], tmp_path)
    assert execute_run(run_fn, run)["status"] == "finished"
    assert json.loads(run.result_path.read_text())["seen"]["controllers"]["policy"]["seen_avg"] == 0.5
    again = execute_run(run_fn, run)
    assert again["status"] == "skipped" and again["result"]["seen"] and calls == [("m", 0)]

    other.run_dir.mkdir(parents=True)
    with open(other.run_dir / LOCK_FILE, "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another sweep is working in this run
        assert execute_run(run_fn, other)["status"] == "busy"
    assert calls == [("m", 0)] and not other.finished


def test_aggregate_means_intervals_and_paired_differences():
    rates = {("a", 0): 0.9, ("a", 1): 0.7, ("b", 0): 0.6, ("b", 1): 0.6}
    summaries = [{"method": m, "seed": s, "run_dir": f"{m}_{s}",
                  "result": {"seen": _document("seen", {"bar": r, "board": r})}} for (m, s), r in rates.items()]
    aggregate = aggregate_sweep(summaries, reference="a")
    assert aggregate["success"]["a"]["bar"]["mean"] == pytest.approx(0.8)
    assert aggregate["success"]["b"]["seen avg"]["ci95"] == pytest.approx(0.0)
    diff = aggregate["paired_difference_to_reference"]["b"]["seen avg"]
    assert diff["mean"] == pytest.approx(-0.2) and diff["seeds"] == [0, 1]
    assert diff["ci95"] == pytest.approx(12.7062 * math.sqrt(0.02) / math.sqrt(2), rel=1e-4)  # diffs -0.3, -0.1
    table = aggregate_markdown(aggregate)
    assert "| a | 2 |" in table and "b - a" in table
    # Table I's summary: the same statistics as intervals [lo, hi], per method, average and object
    summary = table1_summary(aggregate)["methods"]
    half = 12.7062 * math.sqrt(0.02) / math.sqrt(2)  # seeds 0.9 and 0.7: s = sqrt(0.02), t_0.975,1 = 12.7062
    assert summary["a"]["seeds"] == 2 and summary["a"]["seen_avg"]["mean"] == pytest.approx(0.8)
    # the t interval 0.8 -/+ 1.27 is clipped to the rates a success can take; the raw half-width is kept
    assert summary["a"]["objects"]["bar"]["ci95"] == pytest.approx([0.0, 1.0])
    assert summary["a"]["objects"]["bar"]["t_half_width"] == pytest.approx(half, rel=1e-4)
    assert summary["b"]["seen_avg"]["ci95"] == pytest.approx([0.6, 0.6]) and summary["a"]["unseen_avg"] is None
    assert summary["a"]["seen_avg"]["per_seed"] == {"0": 0.9, "1": 0.7}
    # each run's own trial noise: its split's successes pooled over the objects (18 and 14 of 20), Wilson
    # intervals, beside the spread over seeds
    assert aggregate["success"]["a"]["seen avg"]["per_seed_trials"][0]["successes"] == 18
    seed_intervals = [wilson_interval(18, 20), wilson_interval(14, 20)]
    assert summary["a"]["seen_avg"]["per_seed_ci95"] == {"0": pytest.approx(list(seed_intervals[0])),
                                                          "1": pytest.approx(list(seed_intervals[1]))}
    noise = sum((hi - lo) / 2 for lo, hi in seed_intervals) / 2
    assert summary["a"]["seen_avg"]["trial_half_width"] == pytest.approx(noise)
    assert summary["a"]["seen_avg"]["std"] == pytest.approx(math.sqrt(0.02))
    assert f"| a | {noise:.3f} | {math.sqrt(0.02):.3f} | - | - |" in table1_markdown({"methods": summary})
    assert "| a | 2 | 0.80 [" in table1_markdown({"methods": summary})
    assert "| seed 0: 0.90 / -; seed 1: 0.70 / - |" in table1_markdown({"methods": summary})
    with pytest.raises(ValueError, match="reference"):
        aggregate_sweep(summaries, reference="c")


def test_extra_training_shapes_in_the_seen_evaluation_stay_out_of_the_seen_average():
    """A wider training set's evaluation lists extra shapes (split "extra") beside the paper's seen ones: they are
    reported per object, and neither the seen average nor its pooled trial counts include them."""
    seen = _document("seen", {"bar": 0.9, "cylinder": 0.5})
    extra = _document("extra", {"short_bar": 0.1})["controllers"]["policy"]["objects"]
    seen["controllers"]["policy"]["objects"].update(extra)
    aggregate = aggregate_sweep([{"method": "a", "seed": 0, "run_dir": "a_0", "result": {"seen": seen}}])
    success = aggregate["success"]["a"]
    assert success["short_bar"]["mean"] == pytest.approx(0.1)
    assert success["seen avg"]["mean"] == pytest.approx(0.7)
    assert success["seen avg"]["per_seed_trials"][0]["successes"] == 14  # 9 + 5 of 20, not 15 of 30
    assert success["seen avg"]["per_seed_trials"][0]["trials"] == 20


def _write_run_records(run_dir, teacher: float, mean_p: float, ratio: float, kept_final: float) -> None:
    run_dir.mkdir(parents=True)
    (run_dir / "stage2_report.json").write_text(json.dumps({
        "pipeline": {"teacher": {"success": teacher}, "teacher_mean_priv": {"success": mean_p},
                     "encoder_before_finetuning": {"success": 0.5}},
        "student_rollouts": {"loss_ratio_to_trivial": ratio, "early_loss_ratio_to_trivial": 0.9}}))
    (run_dir / "stage3_selection.json").write_text(json.dumps({
        "kept": "last", "last": {"final": {"success": kept_final}}, "best": {"final": {"success": 0.0}}}))


def test_run_diagnostics_read_the_pipeline_records_and_average_over_seeds(tmp_path):
    _write_run_records(tmp_path / "d0", teacher=0.9, mean_p=0.5, ratio=0.3, kept_final=0.6)
    _write_run_records(tmp_path / "d1", teacher=0.8, mean_p=0.6, ratio=0.5, kept_final=0.7)
    (tmp_path / "m0").mkdir()
    (tmp_path / "m0" / "mappo_selection.json").write_text(json.dumps({
        "kept": "best", "last": {"final": {"success": 0.1}}, "best": {"final": {"success": 0.4}}}))
    (tmp_path / "d0" / "object_probe.json").write_text(json.dumps({"loss_ratio_to_trivial": {
        "early": {"identity": 0.9, "mass": 1.0, "friction": 1.0}, "late": {"identity": 0.1, "mass": 0.8,
                                                                          "friction": None}}}))
    one = run_diagnostics(tmp_path / "d0")
    assert one["probe_identity_early"] == 0.9 and one["probe_mass_late"] == 0.8 and "probe_friction_late" not in one
    assert one["teacher_true_p"] == 0.9 and one["held_out_success"] == 0.6  # the kept iterate: the last
    assert one["privileged_worth"] == pytest.approx(0.4) and one["encoder_early_loss_ratio"] == 0.9
    assert run_diagnostics(tmp_path / "m0") == {"held_out_success": 0.4}  # a MAPPO run: the kept best
    table = method_diagnostics([("dereco", tmp_path / "d0"), ("dereco", tmp_path / "d1"), ("w", tmp_path / "m0")])
    worth = table["dereco"]["privileged_worth"]
    half = 12.706205 * 0.1414214 / math.sqrt(2)  # t_{0.975, 1} * s / sqrt(n), s of (0.4, 0.2)
    # a difference of rates is clipped to [-1, 1]; a loss ratio only below, at 0
    assert worth["mean"] == pytest.approx(0.3) and worth["ci95"] == pytest.approx([0.3 - half, 1.0], rel=1e-5)
    # ratios 0.3 and 0.5: the same spread (the same half-width), mean 0.4
    assert table["dereco"]["encoder_loss_ratio"]["ci95"] == pytest.approx([0.0, 0.4 + half], rel=1e-5)
    assert table["w"]["held_out_success"]["ci95"] is None and "teacher_true_p" not in table["w"]
    aggregate = aggregate_sweep([{"method": "dereco", "seed": 0, "result": {"seen": _document("seen", {"bar": 0.5})}}])
    markdown = table1_markdown(table1_summary(aggregate, table))
    assert "| dereco | 0.65 [" in markdown and "privileged_worth" in markdown


def test_wilson_interval_against_hand_computed_cases():
    # 8 of 10, z^2 = 3.84146: centre (0.8 + 0.19207) / 1.38415 = 0.71674, half z sqrt(0.016 + 0.0096037) / 1.38415
    # = 0.22658, so [0.49016, 0.94332]
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    lo, hi = wilson_interval(0, 20)  # no success: the interval still has width, 0 to z^2 / (n + z^2)
    assert lo == 0.0 and hi == pytest.approx(1.959964**2 / (20 + 1.959964**2), rel=1e-6)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def test_model_based_controllers_are_aggregated_over_trials_and_kept_out_of_the_seed_statistics(tmp_path):
    runs = model_based_runs(["scripted", "oracle"], tmp_path)
    assert [r.run_dir for r in runs] == [tmp_path / "model_based" / "scripted", tmp_path / "model_based" / "oracle"]
    with pytest.raises(ValueError, match="repeat"):
        model_based_runs(["mpc", "mpc"], tmp_path)
    learned = [{"method": "a", "seed": s, "run_dir": f"a_{s}", "result": {"seen": _document("seen", {"bar": r})}}
               for s, r in ((0, 0.9), (1, 0.7))]
    controller = {"method": "scripted", "seed": 0, "run_dir": "model_based/scripted", "kind": "model_based",
                  "result": {"seen": _document("seen", {"bar": 0.8, "board": 0.4}, trials=10),
                             "unseen": _document("unseen", {"hexagon": 1.0}, trials=10)}}
    aggregate = aggregate_sweep(learned + [controller])
    assert list(aggregate["success"]) == ["a"] and "scripted" not in aggregate["paired_difference_to_reference"]
    rates = aggregate["model_based"]["scripted"]
    assert rates["objects"]["bar"]["ci95"] == pytest.approx(list(wilson_interval(8, 10)))
    assert rates["splits"]["seen avg"]["mean"] == pytest.approx(0.6)  # 12 of the 20 seen trials
    assert rates["splits"]["seen avg"]["ci95"] == pytest.approx(list(wilson_interval(12, 20)))
    summary = table1_summary(aggregate)
    assert summary["model_based"]["scripted"]["trials"] == 10
    assert summary["model_based"]["scripted"]["unseen_avg"]["mean"] == 1.0
    assert "| scripted (model-based, 10 trials per object) | - | 0.60 [" in table1_markdown(summary)
    assert "| scripted | 0.80 [0.49, 0.94]" in aggregate_markdown(aggregate)
    with pytest.raises(ValueError, match="no finished training run"):
        aggregate_sweep([controller])


ITERATIONS = 20  # of 2 environments x 10 steps per run


def _evaluation_files(tmp_path) -> None:
    """One-object, 1-second seen and unseen evaluation scenarios."""
    from conftest import shortened_scenario_text

    (tmp_path / "seen.toml").write_text(shortened_scenario_text(
        "eval_seen.toml", ('names = ["bar", "cylinder", "board"]', 'names = ["bar"]')))
    (tmp_path / "unseen.toml").write_text(shortened_scenario_text(
        "eval_unseen.toml",
        ('names = ["hexagon", "triangle", "l_bar", "thick_bar", "octagon", "semi_ellipse"]', 'names = ["hexagon"]')))


def _sweep_command(tmp_path, experiment) -> list[str]:
    import sys

    return [sys.executable, "-m", "hybrid_transport.cli", "sweep", str(experiment), "--out", str(tmp_path / "sweep"),
            "--seen", str(tmp_path / "seen.toml"), "--unseen", str(tmp_path / "unseen.toml"), "--trials", "2",
            "--num-cpus", "2", "--cpus-per-run", "2", "--controllers", "scripted", "--no-progress"]


def summary_file_model_based(tmp_path) -> dict:
    return json.loads((tmp_path / "sweep" / "aggregate" / "summary.json").read_text())["model_based"]


def test_sweep_refuses_a_controller_that_is_not_model_based(tmp_path, tiny_experiment):
    import subprocess
    import sys

    experiment = tiny_experiment("tiny", ["mappo_wo_pi"], [0], ITERATIONS)
    done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "sweep", str(experiment), "--out",
                           str(tmp_path / "sweep"), "--controllers", "scripted,policy"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "'--controllers' names 'policy'" in done.stderr
    assert not (tmp_path / "sweep").exists()


def test_sweep_refuses_an_evaluation_whose_one_hot_is_not_the_training_one(tmp_path, tiny_experiment):
    """A wider training set evaluated on the default eval scenarios (one-hot over three shapes) is refused before
    anything runs, naming the option."""
    import subprocess
    import sys

    from hybrid_transport.paths import scenarios_dir

    experiment = tiny_experiment("tiny", ["dereco"], [0], ITERATIONS)
    experiment.write_text(experiment.read_text().replace(str(tmp_path / "train.toml"),
                                                         str(scenarios_dir() / "train_wide.toml")))
    done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "sweep", str(experiment), "--out",
                           str(tmp_path / "sweep")], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "option '--seen'" in done.stderr and "short_bar" in done.stderr
    assert not (tmp_path / "sweep").exists()


def test_tiny_sweep_finishes_resumes_after_kill_9_is_skipped_when_rerun_and_aggregates(tmp_path, tiny_experiment):
    import os
    import signal
    import subprocess
    import time

    from learning.runs.training_log import column, read_log

    experiment = tiny_experiment("tiny", ["mappo_wo_pi", "mappo_w_pi"], [0, 1], ITERATIONS)
    _evaluation_files(tmp_path)
    command = _sweep_command(tmp_path, experiment)
    first_log = tmp_path / "sweep" / "mappo_wo_pi_seed0" / "mappo_log.csv"
    process = subprocess.Popen(command, cwd=tmp_path, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and process.poll() is None:
            if first_log.is_file() and len(read_log(first_log)) >= 3:
                break
            time.sleep(0.1)
        assert process.poll() is None, f"the sweep ended (status {process.returncode}) before it could be killed"
        os.killpg(process.pid, signal.SIGKILL)  # the whole sweep: driver, Ray's processes, the worker training
        process.wait()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    killed_at = len(read_log(first_log))
    assert 3 <= killed_at < ITERATIONS
    assert not (tmp_path / "sweep" / "mappo_wo_pi_seed0" / "sweep_result.json").exists()

    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert column(read_log(first_log), "iteration").tolist() == list(range(1, ITERATIONS + 1))  # resumed, once each
    for run in sweep_runs(["mappo_wo_pi", "mappo_w_pi"], [0, 1], tmp_path / "sweep"):
        result = json.loads(run.result_path.read_text())
        assert set(result) == {"seen", "unseen"}
        # a finished run keeps what is shipped: no latest or best iterates
        assert (run.run_dir / "policy.pt").is_file() and not (run.run_dir / "latest.pt").exists()
        assert not list(run.run_dir.glob("*_best.pt"))
        assert json.loads((run.run_dir / "object_probe.json").read_text())["scenario"] == "eval_seen"
    aggregate = json.loads((tmp_path / "sweep" / "aggregate" / "aggregate.json").read_text())
    assert aggregate["success"]["mappo_wo_pi"]["bar"]["n"] == 2
    assert "mappo_w_pi" in aggregate["paired_difference_to_reference"]
    assert (tmp_path / "sweep" / "aggregate" / "table.md").read_text().startswith("| method | seeds |")
    summary = json.loads((tmp_path / "sweep" / "aggregate" / "summary.json").read_text())["methods"]
    assert summary["mappo_wo_pi"]["seeds"] == 2 and summary["mappo_wo_pi"]["paper"] == {"seen_avg": 0.70,
                                                                                         "unseen_avg": 0.58}
    assert len(summary["mappo_w_pi"]["unseen_avg"]["ci95"]) == 2
    assert "| mappo_w_pi | 2 |" in (tmp_path / "sweep" / "aggregate" / "table1.md").read_text()
    # the model-based controller met the same episodes: its episode seeds are the policies'
    scripted = json.loads((tmp_path / "sweep" / "model_based" / "scripted" / "sweep_result.json").read_text())
    policy = json.loads(run.result_path.read_text())
    seeds = [[e["seed"] for e in next(iter(doc["controllers"].values()))["objects"]["bar"]["episodes"]]
             for doc in (scripted["seen"], policy["seen"])]
    assert seeds[0] == seeds[1] and len(seeds[0]) == 2
    assert summary_file_model_based(tmp_path)["scripted"]["trials"] == 2
    assert (tmp_path / "sweep" / "aggregate" / "failure_types.png").is_file()
    # what the sweep recorded for a shipped policy, `hybrid-transport evaluate` reproduces episode by episode
    import sys

    evaluated = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", "evaluate", str(tmp_path / "seen.toml"),
                                "--checkpoint", str(run.run_dir / "policy.pt"), "--trials", "2", "--json"],
                               capture_output=True, text=True, timeout=120)
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]

    def episodes(document: dict) -> list[tuple]:
        (result,) = document["controllers"].values()
        return [(e["seed"], e["outcome"], round(e["final_error_m"], 9)) for e in result["objects"]["bar"]["episodes"]]

    assert episodes(json.loads(evaluated.stdout)) == episodes(policy["seen"])

    started = time.monotonic()
    again = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and again.stdout.count(": skipped") == 5, again.stdout
    assert time.monotonic() - started < 60  # no Ray, no training: every run was finished


def test_run_progress_reads_how_far_an_unfinished_cell_got(tmp_path):
    from learning.runs.checkpoints import LATEST, save_checkpoint

    fresh, started, running = sweep_runs(["m"], [0, 1, 2], tmp_path)
    assert run_progress(fresh) == "not started"
    started.run_dir.mkdir(parents=True)
    assert run_progress(started) == "started"
    running.run_dir.mkdir(parents=True)
    (running.run_dir / "run.json").write_text(json.dumps({"budget.steps": 5_600_000}))
    save_checkpoint(running.run_dir / LATEST, {"stage": "stage1", "env_steps": 1_250_000, "total_env_steps": 1_250_000})
    assert run_progress(running) == "in progress: stage1 at 1.25 M of 5.60 M environment steps"
    running.result_path.write_text(json.dumps({"method": "m", "seed": 2, "result": {}}))
    assert run_progress(running) == "finished"



def test_each_run_of_a_sweep_gets_a_worker_process_of_its_own(tmp_path, monkeypatch):
    """A worker reused across runs keeps the code it imported for the first run while it reads data files edited
    since (a catalog with a new split once failed a run that way); a process per run reads both afresh."""
    import importlib
    import os
    import sys

    from learning.experiments.sweep import run_sweep

    (tmp_path / "pid_run.py").write_text("import os\n\ndef run(method, seed, run_dir):\n"
                                         "    return {'pid': os.getpid()}\n")
    monkeypatch.syspath_prepend(str(tmp_path))  # the workers import the run function by module name
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), *sys.path]))
    run_fn = importlib.import_module("pid_run").run
    runs = sweep_runs(["m"], [0, 1, 2], tmp_path / "sweep")
    summaries = run_sweep(runs, run_fn, num_cpus=1, cpus_per_run=1, progress=False)
    pids = [summary["result"]["pid"] for summary in summaries]
    assert all(summary["status"] == "finished" for summary in summaries)
    assert len(set(pids)) == 3 and os.getpid() not in pids
