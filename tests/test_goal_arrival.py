"""The goal-arrival probe: how close each episode's object comes to the goal and where it ends."""

import dataclasses
import json

import pytest

from controllers.registry import controller_factory
from hybrid_transport.cli import main
from hybrid_transport.evaluation import EpisodeRecord, evaluate, object_scenario
from hybrid_transport.goal_arrival import ArrivalRecord, record_arrivals, summarize_arrivals, trace_steps
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.scenario import load_scenario


@pytest.fixture(scope="module")
def seen():
    scenario = load_scenario(scenarios_dir() / "eval_seen.toml")
    return scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=2))


def _record(outcome: str, distances: tuple[float, ...], held: bool = True, friction: float = 0.5) -> ArrivalRecord:
    episode = EpisodeRecord("hexagon", seed=0, env_index=0, episode_index=0, mass=0.5, friction=friction,
                            table_height=0.4, outcome=outcome, final_error_m=distances[-1], interventions=0,
                            limit_violations=0, episode_return=0.0)
    return ArrivalRecord.from_distances(episode, list(distances), held)


def test_summary_of_hand_made_records():
    """Known answers: one success, one transport failure that arrived and left, one that never arrived."""
    records = [_record("success", (0.6, 0.3, 0.05, 0.04)),
               _record("transport", (0.6, 0.2, 0.02, 0.18), friction=0.6),
               _record("transport", (0.6, 0.4, 0.3, 0.3), held=False, friction=0.8)]
    summary = summarize_arrivals(records, radius=0.1)
    assert summary["episodes"] == 3 and summary["success_rate"] == pytest.approx(1 / 3)
    assert summary["transport_rate"] == pytest.approx(2 / 3)
    assert summary["arrived"] == pytest.approx(2 / 3) and summary["arrived_and_left"] == pytest.approx(1 / 3)
    assert summary["transport_arrived"] == 0.5
    transport = summary["transport"]
    assert transport["closest_m"]["median"] == pytest.approx(0.16)  # of 0.02 and 0.30
    assert transport["closest_step"]["median"] == 2  # the first of a repeated minimum counts
    assert transport["departure_m"]["median"] == pytest.approx(0.08)  # of 0.16 and 0.0
    assert transport["held_at_end"] == 0.5 and transport["mean_friction"] == pytest.approx(0.7)
    assert summary["success"]["final_m"]["median"] == pytest.approx(0.04)


def test_the_trace_keeps_every_fifth_step_and_the_last():
    record = _record("success", tuple(0.5 - 0.001 * t for t in range(12)))
    assert trace_steps(12) == [0, 5, 10, 11]
    assert record.trace == pytest.approx((0.5, 0.495, 0.49, 0.489)) and record.closest_step == 11


def test_a_trace_that_does_not_end_at_the_evaluations_final_error_is_refused():
    episode = _record("success", (0.5, 0.05)).episode
    with pytest.raises(RuntimeError, match="the trace ends at 0.06 m, the evaluation recorded 0.05 m"):
        ArrivalRecord.from_distances(episode, [0.5, 0.06], held_at_end=True)


def test_no_transport_failure_leaves_its_figures_empty():
    summary = summarize_arrivals([_record("success", (0.5, 0.05))], radius=0.1)
    assert summary["transport_arrived"] is None and summary["transport"]["closest_m"] is None
    assert summary["transport"]["episodes"] == 0


def test_the_probe_plays_the_evaluations_episodes_and_ends_at_their_final_errors(seen):
    """Agreement with an independent run: the probe's outcomes and final distances are those ``evaluate`` records
    for the same seeds; the object-aware oracle carries the bar to the goal and keeps it there, held."""
    bar = object_scenario(seen, "bar", 2)
    make = controller_factory("oracle", bar)
    evaluated = evaluate(bar, make, trials=2, progress=False)["objects"]["bar"]["episodes"]
    probed = record_arrivals(bar, make, "bar", 2, bar.evaluation.seed)
    assert [r.episode.outcome for r in probed] == [e["outcome"] for e in evaluated] == ["success", "success"]
    assert [r.episode.final_error_m for r in probed] == pytest.approx([e["final_error_m"] for e in evaluated],
                                                                      abs=1e-5)
    assert [r.episode.friction for r in probed] == [e["friction"] for e in evaluated]
    for r in probed:
        assert r.steps == bar.episode_steps and r.held_at_end and len(r.trace) == len(trace_steps(r.steps))
        assert r.trace[0] > 0.3 and r.closest <= r.episode.final_error_m <= bar.task.success_radius
        assert r.trace[-1] == pytest.approx(r.episode.final_error_m, abs=5e-4)  # the trace's mm resolution


def test_the_command_writes_its_report_and_plot(tmp_path):
    out = tmp_path / "arrival"
    assert main(["probe-arrival", str(scenarios_dir() / "eval_seen.toml"), "--controllers", "scripted",
                 "--episodes", "1", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "goal_arrival.json").read_text())
    assert set(report["controllers"]["scripted"]) == {"bar", "cylinder", "board"}
    assert len(report["records"]["scripted"]) == 3 and (out / "goal_arrival.png").stat().st_size > 0
