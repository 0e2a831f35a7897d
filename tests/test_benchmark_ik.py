"""The ik benchmark runs end to end and reports every figure the CLI promises (no timing asserts)."""

from __future__ import annotations

import argparse
import json
import warnings

from hybrid_transport.benchmarks import ik
from hybrid_transport.kinematics.qp import SOLVERS


def test_ik_benchmark_reports_all_figures() -> None:
    parser = argparse.ArgumentParser()
    ik.add_arguments(parser)
    args = parser.parse_args(["--num-envs", "2", "--steps", "30", "--batch-size", "16"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = ik.run(args)
    json.dumps(result)  # one JSON object
    for key in ("median_us", "p99_us", "batch_size", "batch_per_robot_us", "mink_median_us", "speedup_vs_mink",
                "speedup_batched_vs_mink"):
        assert key in result
    assert result["config"]["half_space"] is True and result["config"]["guard_points"] == 12
    assert result["reference_mink_us"] == 87
    assert result["median_us"] > 0 and result["mink_median_us"] > 0
    assert set(result["solver_median_us"]) == set(SOLVERS)
    assert result["states"] == 2 * 2 * 30
    assert result["mink_failures"] == 0
