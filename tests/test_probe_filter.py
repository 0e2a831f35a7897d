"""The filter-usage probe: how much of each command the safety filter rewrote, and what bound it."""

import dataclasses
import json
import re

import numpy as np
import pytest

from controllers.registry import controller_factory
from hybrid_transport.cli.main import main
from hybrid_transport.evaluation.episodes import evaluate, object_scenario
from hybrid_transport.kinematics.safety_filter import FilterStatus
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.probes.filter import (
    COMPONENTS,
    FilterTracker,
    acceleration_step,
    probe_filter_usage,
    record_filter_usage,
    summarize_filter_usage,
)
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.rewards import OUTCOME_CODE


def _output(reference, applied, previous, done, status):
    """One environment's step output with only what the tracker reads."""
    return EnvOutput(obs=np.zeros((1, 2, 27)), priv=np.zeros((1, 2, 0)), critic_obs=np.zeros((1, 2, 54)),
                     reward=np.zeros((1, 2)), done=np.array([done]), truncated=np.array([done]),
                     info={"filter_reference": np.array([reference], dtype=float),
                           "applied_command": np.array([applied], dtype=float),
                           "previous_command": np.array([previous], dtype=float),
                           "filter_status": np.array([[int(rung) for rung in status]]),
                           "outcome": np.array([OUTCOME_CODE["success"] if done else -1])})


def test_counts_of_a_hand_made_episode():
    """Known answers: robot 0 asks 0.5 m/s forward and the filter ramps it at 0.1 per step (the acceleration
    limit); robot 1's first command passes, its second is cut by a bound that is not the acceleration window, its
    third is invalid (NaN, braked)."""
    nan = [np.nan] * 5
    tracker = FilterTracker("bar", np.full(5, 0.1))
    tracker(EnvOutput(obs=np.zeros((1, 2, 27)), priv=np.zeros((1, 2, 0)), critic_obs=np.zeros((1, 2, 54))))
    steps = [
        ([[0.5, 0, 0, 0, 0], [0, 0, 0.05, 0, 0]], [[0.1, 0, 0, 0, 0], [0, 0, 0.05, 0, 0]]),
        ([[0.5, 0, 0, 0, 0], [0, 0, 0.05, 0, 0]], [[0.2, 0, 0, 0, 0], [0, 0, 0.02, 0, 0]]),
        ([[0.5, 0, 0, 0, 0], nan], [[0.3, 0, 0, 0, 0], [0, 0, 0, 0, 0]]),
    ]
    for t, (reference, applied) in enumerate(steps):
        done = t == len(steps) - 1
        previous = np.zeros((2, 5)) if done else np.array(applied)  # a reset zeroes the previous command
        status = (FilterStatus.OK, FilterStatus.INVALID_REFERENCE if done else FilterStatus.OK)
        tracker(_output(reference, applied, previous, done, status))
    (record,) = tracker.records
    assert record.robot_steps == 5 and record.changed_steps == 4
    assert record.changed == (3, 0, 1, 0, 0) and record.at_acceleration_limit == (3, 0, 0, 0, 0)
    assert record.abs_change == pytest.approx((0.4 + 0.3 + 0.2, 0, 0.03, 0, 0))
    assert record.abs_reference == pytest.approx((1.5, 0, 0.1, 0, 0))
    summary = summarize_filter_usage([record])
    assert summary["changed_share"] == pytest.approx(0.8) and summary["success_rate"] == 1.0
    vx, lift = summary["components"]["base_vx"], summary["components"]["arm_lift"]
    assert vx["relative_change"] == pytest.approx(0.6) and vx["at_acceleration_limit_share_of_changed"] == 1.0
    assert lift["relative_change"] == pytest.approx(0.3) and lift["at_acceleration_limit_share_of_changed"] == 0.0
    assert summary["components"]["base_vy"]["at_acceleration_limit_share_of_changed"] is None  # never changed
    assert summary["rungs_share"]["invalid_reference"] == pytest.approx(1 / 6)
    assert summary["rungs_share"]["ok"] == pytest.approx(5 / 6)


def test_a_disabled_filter_changes_only_what_exceeds_the_velocity_range(seen):
    """Physics of the switch: with the safety filter off the reference reaches the actuators unchanged, but for
    the clip to the velocity range; the blind scripted controller stays inside that range, so nothing changes.
    With the filter on, the same controller's commands are changed somewhere, and never all of them."""
    bar = object_scenario(seen, "bar", 2)
    off = bar.replace(safety_filter=dataclasses.replace(bar.safety_filter, enabled=False))
    make = controller_factory("scripted", bar)
    unfiltered = summarize_filter_usage(record_filter_usage(off, make, "bar", 2, bar.evaluation.seed))
    assert unfiltered["changed_share"] == 0.0 and unfiltered["rungs_share"]["ok"] == 1.0
    filtered = summarize_filter_usage(record_filter_usage(bar, make, "bar", 2, bar.evaluation.seed))
    assert 0.0 < filtered["changed_share"] < 0.5


def test_the_probe_plays_the_evaluations_episodes(seen):
    """Agreement with an independent run: the probe's outcomes are those of ``evaluate`` on the same seeds, and
    it counts as changed no more robot-steps than the environment counted interventions."""
    bar = object_scenario(seen, "bar", 2)
    make = controller_factory("scripted", bar)
    evaluated = evaluate(bar, make, trials=2, progress=False)["objects"]["bar"]["episodes"]
    probed = sorted(record_filter_usage(bar, make, "bar", 2, bar.evaluation.seed), key=lambda r: r.episode)
    assert [r.outcome for r in probed] == [e["outcome"] for e in evaluated]
    for record, episode in zip(probed, evaluated):
        assert 0 < record.changed_steps <= episode["interventions"]


def test_report_and_cli_write_what_they_say(seen, tmp_path, capsys):
    report = probe_filter_usage(seen, {"oracle": controller_factory("oracle", seen)}, episodes=1, progress=False)
    oracle = report["controllers"]["oracle"]
    assert set(oracle) == {"bar", "cylinder", "board", "all"} and oracle["all"]["episodes"] == 3
    assert list(oracle["all"]["components"]) == list(COMPONENTS)
    assert report["acceleration_step"] == pytest.approx(acceleration_step(seen).tolist())
    assert main(["probe-filter", str(scenarios_dir() / "eval_seen.toml"), "--controllers", "scripted",
                 "--trials", "1", "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    written = json.loads((tmp_path / "o" / "filter_usage.json").read_text())
    assert written["controllers"]["scripted"]["all"]["episodes"] == 3
    assert (tmp_path / "o" / "filter_usage.png").stat().st_size > 0
    assert json.loads(capsys.readouterr().out)["scripted"]["success"] == written["controllers"]["scripted"]["all"][
        "success_rate"]


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "nobody"], "'--controllers' names 'nobody'"),
    ([], "nothing to probe"),
])
def test_bad_options_are_refused_before_any_episode(tmp_path, capsys, argv, message):
    assert main(["probe-filter", str(scenarios_dir() / "eval_seen.toml"), "--out", str(tmp_path / "o"), *argv]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "o").exists()
