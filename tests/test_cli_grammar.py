"""The command line's one grammar (issue 34, item 3): the scenario positional, one spelling per option (the old
ones refused naming the new), contradictory flags refused, ``--version``, ``--out`` never empty nor defaulting
into a checkpoint's folder, and help texts in plain words with their defaults and an example."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from importlib.metadata import entry_points, version
from pathlib import Path

import pytest

from hybrid_transport.cli.bench import BENCHMARKS_GROUP, benchmark_parser
from hybrid_transport.cli.main import build_parser, main
from hybrid_transport.cli.options import output_dir_or_fresh, plain_text

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "scenarios/eval_seen.toml"
RUN = "checkpoints/table1/dereco_seed0"
#: the commands that need a scenario, with the rest of a minimal command line
NEEDS_SCENARIO = {
    "run": [], "compare": ["--controllers", "scripted"], "evaluate": ["--checkpoint", RUN],
    "probe-object": ["--checkpoint", RUN], "probe-belief": ["--checkpoint", RUN],
    "probe-grasp": ["--controllers", "scripted"], "probe-filter": ["--controllers", "scripted"],
    "probe-arrival": ["--controllers", "scripted"],
}
SPHINX_MARKUP = re.compile(r":[a-z]+:`|``|\.\. [a-z]+::")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def _refusal(capsys, argv: list[str]) -> str:
    """The one line a refused command line prints (exit status 2, nothing on stdout)."""
    assert main(argv) == 2
    captured = capsys.readouterr()
    message = captured.err.strip()
    assert message.startswith("error: ") and "\n" not in message and captured.out == "", captured.err
    return message


@pytest.mark.parametrize("command", sorted(NEEDS_SCENARIO))
def test_the_scenario_is_positional_wherever_a_command_needs_one(command):
    args = build_parser().parse_args([command, SCENARIO, *NEEDS_SCENARIO[command]])
    assert args.scenario == SCENARIO


@pytest.mark.parametrize("argv, hint", [
    (["probe-grasp", SCENARIO, "--policy", "x.pt"], "--policy is now --checkpoint"),
    (["probe-arrival", SCENARIO, "--controllers", "scripted", "--episodes", "3"], "--episodes is now --trials"),
    (["probe-object", SCENARIO, "--checkpoint", RUN, "--episodes", "3"], "--episodes is now --trials"),
    (["probe-belief", SCENARIO, "--checkpoint", RUN, "--episodes", "3"], "--episodes is now --trials"),
    (["probe-encoder", "--checkpoint", RUN, "--episodes", "3"], "--episodes is now --trials"),
    (["evaluate", RUN, "--scenario", SCENARIO], "--scenario is now positional: hybrid-transport evaluate SCENARIO"),
    (["probe-object", RUN, "--scenario", SCENARIO], "--scenario is now positional"),
    (["probe-belief", RUN, "--scenario", SCENARIO], "--scenario is now positional"),
    (["evaluate", f"{RUN}/policy.pt", "--checkpoint", RUN], "the checkpoint is now an option (evaluate SCENARIO "
                                                            "--checkpoint PATH)"),
    (["probe-object", RUN, "--checkpoint", RUN], "the checkpoint is now an option"),
    (["probe-encoder", RUN], f"a positional argument ('{RUN}') is now --checkpoint RUN"),
    (["bench", "env", "--batch", "4"], "--batch is now --num-envs"),
    (["bench", "physics", "--batch", "4"], "--batch is now --num-envs"),
    (["bench", "ik", "--envs", "4"], "--envs is now --num-envs"),
    (["bench", "filter", "--episodes", "4"], "--episodes is now --trials"),
])
def test_an_old_spelling_is_refused_naming_the_new_one(capsys, argv, hint):
    assert hint in _refusal(capsys, argv)


@pytest.mark.parametrize("argv, fragment", [
    (["compare", SCENARIO, "--controllers", "scripted", "--no-safety-filter", "--filter-on-only"],
     "argument --filter-on-only: not allowed with argument --no-safety-filter"),
    (["sweep", "scenarios/experiments/smoke.toml", "--address", "auto", "--num-cpus", "2"],
     "argument --num-cpus: not allowed with argument --address"),
    (["run", "scenarios/quickstart.toml", "--controller", "scripted", "--checkpoint", f"{RUN}/policy.pt"],
     "'--checkpoint' is for the 'policy' controller, which --controller = 'scripted' does not run"),
    (["compare", SCENARIO, "--controllers", "scripted,mpc", "--checkpoint", f"{RUN}/policy.pt"],
     "which --controllers = 'scripted,mpc' does not run"),
])
def test_contradictory_flags_are_refused(capsys, argv, fragment):
    assert fragment in _refusal(capsys, argv)


def test_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"hybrid-transport {version('hybrid_transport')}"


@pytest.mark.parametrize("argv", [
    ["run", "scenarios/quickstart.toml"], ["compare", SCENARIO, "--controllers", "scripted"],
    ["evaluate", SCENARIO, "--checkpoint", RUN], ["probe-grasp", SCENARIO, "--controllers", "scripted"],
    ["probe-object", SCENARIO, "--checkpoint", RUN], ["probe-belief", SCENARIO, "--checkpoint", RUN],
    ["probe-encoder", "--checkpoint", RUN], ["demo"], ["plot-training", RUN],
    ["train", "scenarios/experiments/smoke.toml"],
])
def test_an_empty_out_is_refused(capsys, argv):
    assert "'--out' is empty" in _refusal(capsys, [*argv, "--out", ""])


def test_a_default_output_folder_is_fresh_under_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert output_dir_or_fresh("given", "probe-grasp", "eval_seen") == "given"
    assert output_dir_or_fresh(None, "probe-grasp", "eval_seen") == str(Path("runs/probe-grasp-eval_seen"))
    Path("runs/probe-grasp-eval_seen").mkdir(parents=True)  # empty: still fresh
    assert output_dir_or_fresh(None, "probe-grasp", "eval_seen") == str(Path("runs/probe-grasp-eval_seen"))
    (tmp_path / "runs/probe-grasp-eval_seen/report.json").write_text("{}")
    assert output_dir_or_fresh(None, "probe-grasp", "eval_seen") == str(Path("runs/probe-grasp-eval_seen-2"))
    assert output_dir_or_fresh(None, "demo") == str(Path("runs/demo"))


def test_probe_object_writes_into_a_fresh_runs_folder_not_the_checkpoints(tmp_path, monkeypatch, capsys):
    from conftest import shortened_scenario_text
    from test_policy_controller import policy_checkpoint

    from learning.runs.checkpoints import save_checkpoint

    monkeypatch.chdir(tmp_path)
    (tmp_path / "seen.toml").write_text(shortened_scenario_text("eval_seen.toml"))
    policy = save_checkpoint(tmp_path / "shipped" / "policy.pt", policy_checkpoint(uses_priv=True, recurrent=False))
    assert main(["probe-object", "seen.toml", "--checkpoint", str(policy), "--trials", "4", "--no-progress",
                 "--json"]) == 0
    assert sorted(p.name for p in policy.parent.iterdir()) == ["policy.pt"]  # nothing written beside the policy
    report = json.loads((tmp_path / "runs" / "probe-object-seen" / "object_probe.json").read_text())
    assert json.loads(capsys.readouterr().out)["episodes_per_object"] == report["episodes_per_object"] == 4


def _help_pages() -> dict[str, str]:
    """Every command's and benchmark's ``--help`` text, and the top level's."""
    parser = build_parser()
    pages = {"hybrid-transport": parser.format_help()}
    pages |= {name: sub.format_help() for name, sub in _subparsers(parser).items()}
    pages |= {f"bench {name}": benchmark_parser(name)[1].format_help()
              for name in sorted(entry_points(group=BENCHMARKS_GROUP).names)}
    return pages


def test_help_texts_are_free_of_sphinx_markup():
    for name, page in _help_pages().items():
        assert not SPHINX_MARKUP.search(page), f"{name} --help prints markup: {SPHINX_MARKUP.search(page)[0]!r}"


def test_plain_text_strips_roles_literals_and_directives():
    doc = ("See :func:`~a.b.run` and :mod:`a.b`, :class:`the env <a.Env>`, ``--json``.\n\n"
           ".. math:: x = 1\n\nExample::")
    assert plain_text(doc) == "See run and a.b, the env, --json.\n\nx = 1\n\nExample:"


def test_every_command_shows_an_example_and_its_defaults(monkeypatch):
    monkeypatch.setenv("COLUMNS", "1000")  # no wrapping: a default's text is on one line
    for name, sub in _subparsers(build_parser()).items():
        page = sub.format_help()
        assert f"example:\n  hybrid-transport {name}" in page, name
        for action in sub._actions:
            shown = action.default not in (None, False, [], "", argparse.SUPPRESS) and action.option_strings
            if shown and "default" not in (action.help or ""):
                assert f"(default: {action.default})" in page, f"{name} {action.option_strings[0]}"


def test_the_help_of_every_command_imports_no_heavy_module():
    code = ("import sys; from hybrid_transport.cli.main import build_parser; build_parser(); "
            "print(sorted(m for m in ('torch', 'mujoco', 'pinocchio', 'ray', 'matplotlib', 'numba') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_commands_defaults_are_the_library_ones():
    from hybrid_transport.cli.evaluation_options import MAX_VIDEO_EPISODES
    from hybrid_transport.config.scenario import OutputSection
    from learning.cli import evaluate, probe_belief, probe_object
    from learning.diagnostics import belief, object
    from learning.runs.policy_evaluation import PRIVILEGE_MODES

    assert probe_object.DEFAULT_TRIALS == object.DEFAULT_EPISODES and probe_object.DEFAULT_SEED == object.DEFAULT_SEED
    assert probe_belief.DEFAULT_TRIALS == belief.DEFAULT_EPISODES
    assert evaluate.PRIVILEGE_CHOICES == PRIVILEGE_MODES
    field = next(f for f in OutputSection.__dataclass_fields__.values() if f.name == "video_episodes")
    assert MAX_VIDEO_EPISODES == field.metadata["range"][1]


@pytest.mark.parametrize("command, module", [("probe-grasp", "grasp"), ("probe-filter", "filter"),
                                             ("probe-arrival", "arrival")])
def test_a_probes_help_names_the_files_it_writes(command, module):
    import importlib

    probe = importlib.import_module(f"hybrid_transport.probes.{module}").PROBE
    page = " ".join(_subparsers(build_parser())[command].format_help().split())
    assert probe.report_file in page and probe.plot_file in page


def test_bench_cli_times_the_help_of_every_command(capsys):
    assert main(["bench", "cli", "--repeats", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    commands = sorted(entry_points(group="hybrid_transport.commands").names)
    assert all(f"{name} --help median_s" in figures for name in commands)
    assert figures["slowest"] in {f"{name} --help" for name in commands} | {"--help", "--version"}
    assert isinstance(figures["all_under_limit"], bool)
