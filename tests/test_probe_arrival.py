"""The goal-arrival probe: how close each episode's object comes to the goal and where it ends."""

import json

import numpy as np
import pytest

from controllers.registry import controller_factory
from hybrid_transport.cli.main import main
from hybrid_transport.evaluation.episodes import EpisodeRecord, evaluate, object_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.probes.arrival import (
    ArrivalRecord,
    EpisodeTrace,
    holding_fit,
    record_arrivals,
    summarize_arrivals,
    trace_steps,
)


def _episode(outcome: str, final_error: float, friction: float = 0.5) -> EpisodeRecord:
    return EpisodeRecord("hexagon", seed=0, env_index=0, episode_index=0, mass=0.5, friction=friction,
                         table_height=0.4, outcome=outcome, final_error_m=final_error, interventions=0,
                         limit_violations=0, episode_return=0.0)


def _record(outcome: str, distances: tuple[float, ...], held: bool = True, friction: float = 0.5,
            goal_vectors: np.ndarray | None = None, commands: np.ndarray | None = None) -> ArrivalRecord:
    steps = len(distances)
    goal_vectors = np.zeros((steps + 1, 2)) if goal_vectors is None else goal_vectors
    commands = np.zeros((steps, 2)) if commands is None else commands
    trace = EpisodeTrace(list(distances), list(goal_vectors), list(commands), held)
    return ArrivalRecord.from_trace(_episode(outcome, distances[-1], friction), trace, radius=0.1)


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
    trace = EpisodeTrace([0.5, 0.06], [np.zeros(2)] * 3, [np.zeros(2)] * 2, held_at_end=True)
    with pytest.raises(RuntimeError, match="the trace ends at 0.06 m, the evaluation recorded 0.05 m"):
        ArrivalRecord.from_trace(_episode("success", 0.05), trace, radius=0.1)


def test_a_trace_whose_goal_vectors_do_not_match_its_steps_is_refused():
    trace = EpisodeTrace([0.5, 0.05], [np.zeros(2)] * 2, [np.zeros(2)] * 2, held_at_end=True)
    with pytest.raises(ValueError, match="an episode of 2 steps needs 3 goal vectors and 2 commands"):
        ArrivalRecord.from_trace(_episode("success", 0.05), trace, radius=0.1)


def test_departure_is_split_along_and_across_the_line_of_the_robots():
    """Known answer: the closest approach after step 1 is observed as g_2; the object ends 0.03 m along the line
    and 0.12 m across it from there."""
    g = np.array([[0.5, 0.0], [0.2, 0.0], [0.01, 0.02], [0.0, -0.05], [0.04, -0.1]])
    record = _record("transport", (0.2, 0.022, 0.05, 0.108), goal_vectors=g)
    assert record.closest_step == 1
    assert record.departure_along == pytest.approx(0.03) and record.departure_across == pytest.approx(0.12)


def test_the_holding_fit_recovers_a_linear_feedback_pooled_over_episodes():
    """Known answer: commands that are exactly w = K g + b after the closest approach give back K and b with
    R^2 = 1, pooled over two episodes; the far-off commands before it (closest after step 3, so the holding
    phase is steps 4 to 29) do not enter the fit."""
    rng = np.random.default_rng(0)
    K, b = np.array([[0.5, -0.1], [-1.5, 0.05]]), np.array([0.004, -0.002])
    distances = (0.5, 0.4, 0.3, 0.01) + tuple(0.02 + 0.001 * t for t in range(26))
    records = []
    for _ in range(2):
        g = rng.normal(scale=0.05, size=(31, 2))
        w = g[:30] @ K.T + b
        w[:4] = 10.0
        records.append(_record("success", distances, goal_vectors=g, commands=w))
    fit = holding_fit([r.holding for r in records])
    assert np.asarray(fit["K"]) == pytest.approx(K) and np.asarray(fit["b_mps"]) == pytest.approx(b)
    assert fit["r2"] == pytest.approx(1.0) and fit["steps"] == 52 and fit["episodes"] == 2


def test_only_an_episode_that_arrived_and_ends_held_has_a_holding_phase():
    assert _record("success", (0.5, 0.05, 0.06)).holding is not None
    assert _record("transport", (0.5, 0.05, 0.2), held=False).holding is None
    assert _record("transport", (0.5, 0.3, 0.2)).holding is None  # never within the 0.1 m radius
    assert holding_fit([]) is None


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
        assert r.holding is not None and max(r.departure_along, r.departure_across) <= bar.task.success_radius
    fit = holding_fit([r.holding for r in probed])
    assert fit["steps"] == sum(r.steps - r.closest_step - 1 for r in probed) and fit["mean_speed_mps"] < 0.22


def test_the_command_writes_its_report_and_plot(tmp_path):
    out = tmp_path / "arrival"
    assert main(["probe-arrival", str(scenarios_dir() / "eval_seen.toml"), "--controllers", "scripted",
                 "--trials", "1", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "goal_arrival.json").read_text())
    assert set(report["controllers"]["scripted"]) == {"bar", "cylinder", "board"}
    assert len(report["records"]["scripted"]) == 3 and (out / "goal_arrival.png").stat().st_size > 0
