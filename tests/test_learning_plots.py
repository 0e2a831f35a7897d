"""Learning-curve statistics and the result figures of learning.experiments.plots."""

import json

import numpy as np
import pytest

from learning.experiments.plots import (
    load_results,
    mean_and_spread,
    moving_average,
    plot_failure_bars,
    plot_learning_curves,
    plot_success_heatmap,
    plot_success_table,
    run_curves,
    success_matrix,
    success_table_markdown,
)
from learning.runs.training_log import LOG_COLUMNS, TrainingLog


def test_moving_average_is_the_trailing_mean_of_finite_values():
    values = np.array([1.0, np.nan, 3.0, 5.0, 7.0])
    expected = [1.0, 1.0, 2.0, 4.0, 5.0]  # windows {1}, {1, nan}, {1, nan, 3}, {nan, 3, 5}, {3, 5, 7}
    np.testing.assert_allclose(moving_average(values, 3), expected)
    np.testing.assert_allclose(moving_average(values[[0, 2, 3]], 1), [1.0, 3.0, 5.0])
    with pytest.raises(ValueError, match="window"):
        moving_average(values, 0)


def test_mean_and_spread_over_seeds_on_the_common_range():
    x = np.arange(5.0)
    curves = [(x, np.full(5, 1.0)), (x[:4], np.full(4, 3.0))]  # the second seed stopped earlier
    grid, mean, std = mean_and_spread(curves, smooth=1, points=4)
    np.testing.assert_allclose(grid, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(mean, 2.0)
    np.testing.assert_allclose(std, 1.0)


def _results(name: str, objects: dict) -> dict:
    return {"scenario": "s", "controllers": {name: {"objects": objects}}}


def _object(split: str, success: float, drop: float) -> dict:
    return {"split": split, "trials": 10, "success_rate": success,
            "failures": {"grasp_lift": 0.0, "drop": drop, "transport": 1.0 - success - drop}}


def test_seen_and_unseen_results_merge_into_one_table(tmp_path):
    seen = tmp_path / "seen.json"
    unseen = tmp_path / "unseen.json"
    seen.write_text(
        json.dumps(_results("DeReCo", {"bar": _object("seen", 0.9, 0.1), "board": _object("seen", 0.7, 0.1)}))
    )
    unseen.write_text(json.dumps(_results("DeReCo", {"hexagon": _object("unseen", 0.5, 0.2)})))
    results = load_results([unseen, seen])
    assert results["controllers"]["DeReCo"]["seen_avg"] == pytest.approx(0.8)
    assert results["controllers"]["DeReCo"]["unseen_avg"] == pytest.approx(0.5)
    table = success_table_markdown(results).splitlines()
    assert table[0] == "| method | bar | board | hexagon | seen avg | unseen avg |"  # seen objects first
    assert table[2] == "| DeReCo | 0.90 | 0.70 | 0.50 | 0.80 | 0.50 |"
    assert plot_success_table(results, tmp_path / "table.png").stat().st_size > 0
    assert plot_failure_bars(results, tmp_path / "bars.png").stat().st_size > 0


def test_learning_curves_from_run_folders(tmp_path):
    for seed in range(2):
        run = tmp_path / f"run{seed}"
        run.mkdir()
        (run / "run.json").write_text(json.dumps({"method": "mappo_wo_pi"}))
        log = TrainingLog(run / "mappo_log.csv", LOG_COLUMNS, key="iteration")
        log.open(resume_after=0)
        for iteration in range(1, 6):
            log.append({"iteration": iteration, "env_steps": 100.0 * iteration, "tracking_reward": 0.1 * seed})
    curves = run_curves([tmp_path / "run0", tmp_path / "run1"])
    assert list(curves) == ["MAPPO w/o PI"] and len(curves["MAPPO w/o PI"]) == 2
    _, mean, std = mean_and_spread(curves["MAPPO w/o PI"], smooth=2)
    np.testing.assert_allclose(mean, 0.05)
    np.testing.assert_allclose(std, 0.05)
    assert plot_learning_curves(curves, tmp_path / "curves.png").stat().st_size > 0
    with pytest.raises(ValueError, match="not a run folder"):
        run_curves([tmp_path])


def test_success_heatmap_means_over_seeds_and_marks_what_is_absent(tmp_path):
    rows = {"DeReCo": {"bar": [1.0, 0.5], "seen avg": [0.75]}, "oracle": {"bar": [1.0]}}
    matrix = success_matrix(rows, ["bar", "seen avg"])
    np.testing.assert_allclose(matrix[0], [0.75, 0.75])
    assert matrix[1, 0] == 1.0 and np.isnan(matrix[1, 1])
    assert plot_success_heatmap(rows, ["bar", "seen avg"], tmp_path / "heat.png").stat().st_size > 0
    with pytest.raises(ValueError, match="row"):
        plot_success_heatmap({}, ["bar"], tmp_path / "empty.png")
