"""The grasp-site probe: where the hands close in the object's frame, summarised per object."""

import dataclasses
import re

import numpy as np
import pytest

from controllers.registry import controller_factory
from hybrid_transport.cli.main import main
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.episodes import evaluate, object_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.probes.grasp import HandRecord, probe_grasp_sites, record_hands, summarize_hands


def test_summary_of_hand_made_records():
    closes = {0: [(0.1, 0.0, 0.0)], 1: [(-0.3, 0.0, 0.0), (-0.2, 0.0, 0.0)], 2: [], 3: [(0.5, 0.0, 0.0)]}
    records = [HandRecord("bar", episode=k // 2, robot=k % 2, closes=tuple(closes[k]),
                          close_steps=tuple(10 * (i + 1) for i in range(len(closes[k]))),
                          hold=(0.2, 0.0, 0.0) if k < 2 else None, outcome="success" if k < 2 else "drop")
               for k in range(4)]
    summary = summarize_hands(records, np.array([[-0.25, 0.0, 0.0], [0.25, 0.0, 0.0]]))
    assert summary["episodes"] == 2 and summary["success_rate"] == 0.5
    assert summary["first_close_abs_x"] == pytest.approx({"q1": 0.2, "median": 0.3, "q3": 0.4})  # of 0.1, 0.3, 0.5
    assert summary["hold_abs_x"]["median"] == pytest.approx(0.2)
    assert summary["never_closed"] == 0.25 and summary["regrasped"] == 0.25 and summary["closes_per_hand"] == 1.0
    assert summary["catalog_grasp_abs_x"] == [0.25, 0.25]
    assert summary["first_close_step"]["median"] == 10 and summary["last_close_step"]["q3"] == 15  # of 10, 20, 10


def test_the_oracle_closes_at_the_catalog_points_and_the_blind_hands_miss_the_boards_handles(seen):
    """Known answers: the object-aware oracle closes each hand at its catalog grasp point, once, and holds there;
    the blind scripted controller closes at one place for every object, 0.16 m out, inside the board's body
    (its handles are at 0.35 m), which it never lifts."""
    factories = {name: controller_factory(name, seen) for name in ("oracle", "scripted")}
    report = probe_grasp_sites(seen, factories, episodes=2, progress=False)
    for name, geometry in report["objects"].items():
        oracle = report["controllers"]["oracle"][name]
        assert oracle["success_rate"] == 1.0 and oracle["regrasped"] == 0.0 and oracle["never_closed"] == 0.0
        assert oracle["first_close_abs_x"]["median"] == pytest.approx(geometry["grasp_abs_x"][0], abs=0.015)
        assert oracle["hold_abs_x"]["median"] == pytest.approx(geometry["grasp_abs_x"][0], abs=0.015)
        blind = report["controllers"]["scripted"][name]
        assert blind["first_close_abs_x"]["median"] == pytest.approx(0.165, abs=0.015)
    assert report["controllers"]["scripted"]["board"]["success_rate"] == 0.0
    assert {r["robot"] for r in report["records"]["oracle"]} == {0, 1}


def test_the_extra_training_shapes_need_their_own_grasp_point_where_the_blind_one_misses():
    """Known answers for train_wide's extra shapes: the oracle closes once at each one's catalog point (0.09 m out
    on the short bar, 0.20 on the long cylinder and inside the flanged bar's cross-pieces) and carries it; the blind
    scripted hands close 0.165 m out, past the short bar's end (0.13), which they never lift."""
    scenario = load_scenario(scenarios_dir() / "eval_seen_wide.toml")
    extra = [name for name in scenario.objects.names if scenario.catalog[name].split == "extra"]
    assert extra == ["short_bar", "long_cylinder", "flanged_bar"]
    scenario = scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=2),
                                objects=dataclasses.replace(scenario.objects, names=tuple(extra)))
    factories = {name: controller_factory(name, scenario) for name in ("oracle", "scripted")}
    report = probe_grasp_sites(scenario, factories, episodes=2, progress=False)
    for name, geometry in report["objects"].items():
        oracle = report["controllers"]["oracle"][name]
        assert oracle["success_rate"] == 1.0 and oracle["regrasped"] == 0.0, name
        assert oracle["hold_abs_x"]["median"] == pytest.approx(geometry["grasp_abs_x"][0], abs=0.015), name
        assert report["controllers"]["scripted"][name]["first_close_abs_x"]["median"] == pytest.approx(0.165,
                                                                                                      abs=0.015)
    assert report["objects"]["short_bar"]["half_length"] == pytest.approx(0.13)
    assert report["controllers"]["scripted"]["short_bar"]["success_rate"] == 0.0
    assert report["controllers"]["scripted"]["long_cylinder"]["success_rate"] == 1.0


def test_the_probe_plays_the_evaluations_episodes(seen):
    """Agreement with an independent run: the probe's outcomes are those of ``evaluate`` on the same seeds."""
    bar = object_scenario(seen, "bar", 2)
    make = controller_factory("scripted", bar)
    evaluated = evaluate(bar, make, trials=2, progress=False)["objects"]["bar"]["episodes"]
    probed = record_hands(bar, make, "bar", 2, bar.evaluation.seed)
    by_episode = {r.episode: r.outcome for r in probed}
    assert [by_episode[k] for k in range(2)] == [e["outcome"] for e in evaluated]


@pytest.mark.parametrize("argv, message", [
    (["--controllers", "scripted,nobody"], "'--controllers' names 'nobody'"),
    (["--controllers", "policy"], "a policy: --checkpoint PATH"),
    ([], "nothing to probe"),
    (["--controllers", "scripted", "--trials", "0"], "argument --trials: 0 is out of range"),
    (["--checkpoint", "nowhere/policy.pt"], "option '--checkpoint' = 'nowhere/policy.pt': .*does not exist"),
])
def test_bad_options_are_refused_before_any_episode(tmp_path, capsys, argv, message):
    assert main(["probe-grasp", str(scenarios_dir() / "eval_seen.toml"), "--out", str(tmp_path / "o"), *argv]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not (tmp_path / "o").exists()
