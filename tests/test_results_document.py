"""The results document (results.json) and its plot (results.png): runs keyed by controller and safety filter, with
provenance; every bar of the plot attributable to its run, zero rates visible, one colour one outcome."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from matplotlib.colors import to_hex

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.plots import FAILURE_COLOURS, FILTER_OFF_HATCH, SUCCESS_COLOUR, results_figure
from hybrid_transport.evaluation.results_document import results_document, run_entry
from hybrid_transport.provenance import file_sha256

TINY = Path(__file__).parent / "data" / "tiny.toml"
OBJECTS = ("bar", "hexagon")


def _result(safety_filter: bool, rates: tuple[float, ...]) -> dict:
    """An evaluation's result with success rates ``rates`` per object; failures all grasp_lift."""
    return {"safety_filter": safety_filter,
            "objects": {name: {"trials": 4, "success_rate": rate,
                               "failures": {"grasp_lift": 1.0 - rate, "drop": 0.0, "transport": 0.0}}
                        for name, rate in zip(OBJECTS, rates)}}


def _document() -> dict:
    runs = [run_entry("scripted", _result(True, (1.0, 0.0))), run_entry("scripted", _result(False, (0.5, 0.0))),
            run_entry("policy", _result(True, (0.75, 1.0)), name="DeReCo")]
    return results_document(load_scenario(TINY), runs, ["/somewhere/bin/hybrid-transport", "compare", str(TINY)])


def test_runs_are_keyed_by_name_and_safety_filter_with_their_label_and_controller():
    runs = _document()["controllers"]
    assert list(runs) == ["scripted", "scripted:filter_off", "DeReCo"]
    assert [(r["controller"], r["safety_filter"], r["label"]) for r in runs.values()] == [
        ("scripted", True, "scripted"), ("scripted", False, "scripted (filter off)"), ("policy", True, "DeReCo")]


def test_the_document_records_the_commit_versions_scenario_file_and_command_line():
    record = _document()["provenance"]
    assert record["scenario"] == {"path": "tests/data/tiny.toml", "sha256": file_sha256(TINY)}
    assert record["command"] == ["hybrid-transport", "compare", str(TINY)]
    assert record["packages"]["numpy"] and record["packages"]["mujoco"]
    assert record["git_commit"] is None or len(record["git_commit"]) == 40


def test_two_runs_with_one_key_are_refused():
    run = run_entry("scripted", _result(True, (1.0, 1.0)))
    with pytest.raises(ValueError, match="'scripted'"):
        results_document(load_scenario(TINY), [run, run])


def test_every_bar_is_labelled_with_its_run_and_a_controllers_filter_runs_are_side_by_side():
    figure = results_figure(_document())
    top, bottom = figure.axes
    for axis in (top, bottom):
        ticks = sorted(zip(axis.get_xticks(), (label.get_text() for label in axis.get_xticklabels())))
        # per object: scripted, its filter-off run next to it, then DeReCo
        assert [text for _, text in ticks] == ["scripted", "scripted (filter off)", "DeReCo"] * len(OBJECTS)
        bars = sorted(axis.patches, key=lambda bar: bar.get_x())
        centres = sorted({round(bar.get_x() + bar.get_width() / 2, 6) for bar in bars})
        assert centres == pytest.approx([x for x, _ in ticks])  # every bar stands on a labelled tick
        assert ticks[1][0] - ticks[0][0] < ticks[2][0] - ticks[1][0]  # the filter pair closer than the next run
    hatched = [bar for bar in top.patches if bar.get_hatch() == FILTER_OFF_HATCH]
    assert len(hatched) == len(OBJECTS)  # the filter-off run's bars, one per object
    plt.close(figure)


def test_a_colour_is_one_outcome_in_both_panels_and_zero_rates_are_marked():
    figure = results_figure(_document())
    top, bottom = figure.axes
    assert {to_hex(bar.get_facecolor()) for bar in top.patches} == {SUCCESS_COLOUR}
    assert {to_hex(bar.get_facecolor()) for bar in bottom.patches} <= set(FAILURE_COLOURS.values())
    # zero success: scripted and its filter-off run on the hexagon; zero failure: scripted on the bar, DeReCo on
    # the hexagon
    assert sum(text.get_text() == "0" for text in top.texts) == 2
    assert sum(text.get_text() == "0" for text in bottom.texts) == 2
    plt.close(figure)
