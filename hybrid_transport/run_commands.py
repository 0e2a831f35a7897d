"""``hybrid-transport run`` and ``compare``: scenario-driven evaluation of controllers.

``run SCENARIO`` evaluates the scenario's controller (or ``--controller``) over its trials and
writes ``results.json``, ``results.png`` and, with ``--video`` or ``output.video``, annotated MP4s of
the first ``--video-episodes`` (default ``output.video_episodes``) episodes into the scenario's results
directory (:mod:`hybrid_transport.episode_video`). ``compare SCENARIO --controllers A,B``
evaluates several controllers on the same paired trials, each with the safety filter on and off.
Both print a per-object table, or the JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from hybrid_transport.evaluation import evaluate, format_table
from hybrid_transport.plots import plot_results
from hybrid_transport.scenario import Scenario, ScenarioError, load_scenario

FILTER_OFF_SUFFIX = " (filter off)"


def add_run_commands(subparsers: argparse._SubParsersAction) -> None:
    run = subparsers.add_parser("run", help="evaluate a scenario's controller over its trials")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--controller", help="controller name (default: the scenario's)")
    _common_options(run)
    run.set_defaults(func=_cmd_run)

    compare = subparsers.add_parser("compare", help="compare controllers (safety filter on and off) on paired trials")
    compare.add_argument("scenario", help="scenario TOML file")
    compare.add_argument("--controllers", required=True, help="comma-separated controller names, e.g. scripted,mpc")
    compare.add_argument("--filter-on-only", action="store_true", help="skip the safety-filter-off runs")
    _common_options(compare)
    compare.set_defaults(func=_cmd_compare)


def _common_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, help="episodes per object (default: the scenario's)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--out", help="results directory (default: the scenario's output.results_dir)")
    parser.add_argument("--video", action="store_true", help="record the first episode(s) as MP4")
    parser.add_argument(
        "--video-episodes", type=int, metavar="N",
        help="record the first N episodes, one MP4 each (implies --video; default: the scenario's output.video_episodes)",
    )
    parser.add_argument("--no-safety-filter", action="store_true", help="run with the safety filter off")
    parser.add_argument("--checkpoint", help="trained policy for the 'policy' controller")


def _load(args: argparse.Namespace) -> Scenario:
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as error:
        raise SystemExit(f"error: {error}") from error
    if args.trials is not None and args.trials < 1:
        raise SystemExit(f"error: --trials must be >= 1, got {args.trials}")
    if args.video_episodes is not None and args.video_episodes < 1:
        raise SystemExit(f"error: --video-episodes must be >= 1, got {args.video_episodes}")
    return scenario


def _options(scenario: Scenario, name: str, args: argparse.Namespace) -> dict:
    options = scenario.controller.options_of(name)
    if name == "policy" and args.checkpoint:
        options["checkpoint"] = args.checkpoint
    return options


def _video_episodes(scenario: Scenario, args: argparse.Namespace) -> int:
    return args.video_episodes or max(1, scenario.output.video_episodes)


def _evaluate_named(
    scenario: Scenario, name: str, args: argparse.Namespace, safety_filter: bool | None, video: Path | None
) -> dict:
    from controllers.registry import controller_factory

    try:
        make = controller_factory(name, scenario, _options(scenario, name, args))
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    started = time.perf_counter()
    result = evaluate(
        scenario, make, trials=args.trials, safety_filter=safety_filter, video_path=video,
        video_episodes=_video_episodes(scenario, args), description=name,
    )
    result["safety_filter"] = scenario.safety_filter.enabled if safety_filter is None else safety_filter
    result["wall_s"] = time.perf_counter() - started
    return result


def report_results(results: dict, out: Path | None, as_json: bool) -> int:
    """Write ``results.json`` and ``results.png`` into ``out`` (if given); print JSON or the table."""
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(results, indent=2))
        plot_results(results, out / "results.png")
    if as_json:
        print(json.dumps(results))
    else:
        print(format_table(results))
        if out is not None:
            print(f"\nwrote {out / 'results.json'} and {out / 'results.png'}", file=sys.stderr)
    return 0


def _out_dir(scenario: Scenario, args: argparse.Namespace) -> Path:
    return Path(args.out or scenario.output.results_dir)


def _video_path(scenario: Scenario, args: argparse.Namespace, out: Path, name: str) -> Path | None:
    wanted = args.video or args.video_episodes is not None or (
        scenario.output.video and scenario.output.video_episodes > 0
    )
    return out / f"{name.replace(' ', '_')}_episode.mp4" if wanted else None


def _cmd_run(args: argparse.Namespace) -> int:
    scenario = _load(args)
    name = args.controller or scenario.controller.name
    out = _out_dir(scenario, args)
    safety = False if args.no_safety_filter else None
    result = _evaluate_named(scenario, name, args, safety, _video_path(scenario, args, out, name))
    return report_results({"scenario": scenario.name, "controllers": {name: result}}, out, args.json)


def _cmd_compare(args: argparse.Namespace) -> int:
    scenario = _load(args)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    if not names:
        raise SystemExit("error: --controllers needs at least one name")
    out = _out_dir(scenario, args)
    controllers: dict[str, dict] = {}
    for name in names:
        controllers[name] = _evaluate_named(scenario, name, args, True, _video_path(scenario, args, out, name))
        if not args.filter_on_only:
            controllers[name + FILTER_OFF_SUFFIX] = _evaluate_named(scenario, name, args, False, None)
    return report_results({"scenario": scenario.name, "controllers": controllers}, out, args.json)
