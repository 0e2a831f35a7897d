"""Sweep bookkeeping and aggregation: finished runs are skipped, locked runs are left alone, statistics are right."""

from __future__ import annotations

import fcntl
import json
import math

import pytest

from learning.sweep import LOCK_FILE, aggregate_markdown, aggregate_sweep, execute_run, mean_interval, sweep_runs


def _document(split: str, rates: dict[str, float]) -> dict:
    objects = {name: {"split": split, "success_rate": rate,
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
    assert [(r.method, r.seed) for r in runs] == [("dereco", 0), ("dereco", 1), ("mappo_wo_pi", 0), ("mappo_wo_pi", 1)]
    assert runs[1].run_dir == tmp_path / "dereco_seed1"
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
    with pytest.raises(ValueError, match="reference"):
        aggregate_sweep(summaries, reference="c")
