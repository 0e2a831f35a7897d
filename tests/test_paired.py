"""Paired comparison of two results on the same episodes: known answers, and refusals of files that do not pair."""

from __future__ import annotations

import json

import pytest

from hybrid_transport.cli.main import main
from hybrid_transport.config.schema import InputError
from hybrid_transport.evaluation.paired import load_outcomes, mcnemar_exact_p, pair_outcomes, paired_difference


def _episodes(outcomes: str, mass: float = 0.5) -> list[dict]:
    """One record per character: 's' a success, 'd' a drop."""
    return [{"seed": 100, "env_index": i % 4, "episode_index": i // 4, "object_name": "bar", "mass": mass,
             "friction": 0.7, "table_height": 0.4, "outcome": "success" if c == "s" else "drop"}
            for i, c in enumerate(outcomes)]


def _results(path, controllers: dict[str, list[dict]]):
    data = {"scenario": {}, "controllers": {name: {"objects": {"bar": {"episodes": episodes}}}
                                            for name, episodes in controllers.items()}}
    path.write_text(json.dumps(data))
    return path


def test_mcnemar_and_the_paired_difference_have_known_values():
    # 2 against 8 discordant episodes: p = 2 (C(10,0) + C(10,1) + C(10,2)) / 2^10 = 112 / 1024
    assert mcnemar_exact_p(2, 8) == pytest.approx(112 / 1024)
    assert mcnemar_exact_p(8, 2) == mcnemar_exact_p(2, 8)
    assert mcnemar_exact_p(5, 5) == 1.0 and mcnemar_exact_p(0, 0) == 1.0
    assert mcnemar_exact_p(0, 10) == pytest.approx(2 / 1024)
    # n = 100, b = 30, c = 10: difference 0.2, se = sqrt(40 - 400 / 100) / 100 = 0.06
    difference, (low, high) = paired_difference(30, 10, 100)
    assert difference == pytest.approx(0.2)
    assert (low, high) == pytest.approx((0.2 - 1.959964 * 0.06, 0.2 + 1.959964 * 0.06))
    assert paired_difference(10, 0, 10)[1] == (1.0, 1.0)


def test_two_results_pair_episode_by_episode(tmp_path):
    a = _results(tmp_path / "a.json", {"oracle": _episodes("sssssddd")})
    b = _results(tmp_path / "b.json", {"scripted": _episodes("sddsssdd")})
    (row,) = pair_outcomes(load_outcomes(a)[1], load_outcomes(b)[1])
    assert (row.episodes, row.success_a, row.success_b) == (8, 5 / 8, 4 / 8)
    assert (row.only_a, row.only_b) == (2, 1)  # episodes 1, 2 for A; 5 for B
    assert row.mcnemar_p == pytest.approx(1.0)


def test_files_that_do_not_pair_are_refused_naming_why(tmp_path):
    both = _results(tmp_path / "both.json", {"oracle": _episodes("ss"), "mpc": _episodes("sd")})
    with pytest.raises(InputError, match="holds the controllers mpc, oracle: name one"):
        load_outcomes(both)
    with pytest.raises(InputError, match="has no controller 'adaptive'"):
        load_outcomes(both, "adaptive")
    heavier = _results(tmp_path / "heavier.json", {"oracle": _episodes("ss", mass=0.9)})
    with pytest.raises(InputError, match="mass is 0.5 in A and 0.9 in B: not the same episodes"):
        pair_outcomes(load_outcomes(both, "oracle")[1], load_outcomes(heavier)[1])
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds neither results.json nor sweep_result.json"):
        load_outcomes(tmp_path / "empty")
    (tmp_path / "text.json").write_text("not json")
    with pytest.raises(InputError, match="not a JSON results file"):
        load_outcomes(tmp_path / "text.json")


def test_the_pair_command_reads_folders_and_refuses_in_one_line(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _results(tmp_path / "a" / "results.json", {"oracle": _episodes("ssss")})
    _results(tmp_path / "b" / "results.json", {"scripted": _episodes("ddss")})
    assert main(["pair", str(tmp_path / "a"), str(tmp_path / "b"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["objects"][0]["only_a"] == 2 and report["objects"][0]["only_b"] == 0
    assert main(["pair", str(tmp_path / "a"), str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "no such results file" in err and "\n" not in err
