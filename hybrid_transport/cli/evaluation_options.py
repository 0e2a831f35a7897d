"""What the evaluation commands share (``run``, ``compare`` and, for a trained policy, ``evaluate``): their
options, checked before the first episode, the controllers they build, and the report they write and print.

Before the first episode, everything a command reads is checked (the scenario, every controller's options, the
command line's values) and the results directory is created and probed for writing; a bad input is one line
naming the file and key, and exit status 2 (:func:`hybrid_transport.cli.main.main`). A command holds its results
directory from then until its results are written (:func:`~hybrid_transport.results_writing.results_lock`: a
second run into it is refused in one line) and writes them atomically.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from hybrid_transport.config.scenario import OutputSection, Scenario, load_scenario, without_command_filters
from hybrid_transport.config.schema import InputError
from hybrid_transport.machine_limits import MAX_TRIALS
from hybrid_transport.output_dir import prepare_output_dir
from hybrid_transport.results_writing import results_lock, write_together

#: the most episodes ``--video-episodes`` records: the upper bound of the scenario key ``output.video_episodes``
MAX_VIDEO_EPISODES = int(
    next(f for f in dataclasses.fields(OutputSection) if f.name == "video_episodes").metadata["range"][1]
)


def add_evaluation_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``run`` and ``compare`` after their own."""
    parser.add_argument("--trials", type=int, help="episodes per object (default: the scenario's)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--out", help="results directory (default: the scenario's output.results_dir)")
    parser.add_argument("--video", action="store_true", help="record the first episode(s) as MP4")
    parser.add_argument(
        "--video-episodes", type=int, metavar="N",
        help="record the first N episodes, one MP4 each (implies --video; default: the scenario's "
             "output.video_episodes)",
    )
    parser.add_argument("--no-safety-filter", action="store_true", help="run with the safety filter off")
    parser.add_argument("--no-command-filters", action="store_true",
                        help="run with the scenario's command pipeline off (chain, zones, emergency stop)")
    parser.add_argument("--checkpoint", help="trained policy for the 'policy' controller")


def load_checked_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario file and the values of :func:`add_evaluation_options`, all checked."""
    scenario = load_scenario(args.scenario)
    check_trials(args.trials)
    check_video_episodes(args.video_episodes)
    return without_command_filters(scenario) if args.no_command_filters else scenario


def check_trials(trials: int | None) -> None:
    """``--trials``, when given, within [1, MAX_TRIALS] (see hybrid_transport.machine_limits)."""
    if trials is not None and not 1 <= trials <= MAX_TRIALS:
        raise InputError(f"option '--trials' = {trials}: allowed [1, {MAX_TRIALS}] episodes per object")


def check_video_episodes(episodes: int | None) -> None:
    """``--video-episodes``, when given, within [1, MAX_VIDEO_EPISODES] (the range of ``output.video_episodes``)."""
    if episodes is not None and not 1 <= episodes <= MAX_VIDEO_EPISODES:
        raise InputError(f"option '--video-episodes' = {episodes}: allowed [1, {MAX_VIDEO_EPISODES}] episodes")


def _options(scenario: Scenario, name: str, args: argparse.Namespace) -> dict | None:
    """The scenario's options for ``name`` with ``--checkpoint`` (a path from the working directory) in place of its
    checkpoint; None (the scenario's, paths from its folder: controllers.registry.scenario_options) without one."""
    if name == "policy" and args.checkpoint:
        return {**scenario.controller.options_of(name), "checkpoint": args.checkpoint}
    return None


def _video_episodes(scenario: Scenario, args: argparse.Namespace) -> int:
    return args.video_episodes or max(1, scenario.output.video_episodes)


def controller_factories(scenario: Scenario, names: list[str], option: str,
                         args: argparse.Namespace) -> dict[str, Callable]:
    """A checked constructor for every controller the command runs, all built before the first episode."""
    from controllers.registry import CONTROLLERS, check_controller_section, controller_factory

    try:
        check_controller_section(scenario.controller)
    except InputError as error:
        raise InputError(f"{scenario.source}: {error}") from error
    for name in names:
        if name not in CONTROLLERS:
            raise InputError(f"option '{option}' names {name!r}, not a controller: allowed {', '.join(CONTROLLERS)}")
    try:
        return {name: controller_factory(name, scenario, _options(scenario, name, args)) for name in names}
    except InputError as error:
        raise InputError(f"{scenario.source}: {error}") from error


@contextlib.contextmanager
def results_dir(scenario: Scenario, args: argparse.Namespace) -> Iterator[Path]:
    """The results directory, created and probed for writing, and held for this run while the block runs
    (:func:`~hybrid_transport.results_writing.results_lock`); once it holds it, the run says where it writes."""
    if args.out is not None:  # an empty --out is refused, not taken for "the scenario's"
        out = prepare_output_dir(args.out, "option '--out'")
    else:
        out = prepare_output_dir(scenario.output.results_dir, f"{scenario.source}: scenario key 'output.results_dir'")
    with results_lock(out):
        print(f"writing results to {out}", file=sys.stderr)
        yield out


def video_path(scenario: Scenario, args: argparse.Namespace, out: Path, name: str) -> Path | None:
    """Where controller ``name``'s episodes are recorded, or None when the command records none."""
    wanted = args.video or args.video_episodes is not None or (
        scenario.output.video and scenario.output.video_episodes > 0
    )
    return out / f"{name.replace(' ', '_')}_episode.mp4" if wanted else None


def evaluate_controller(
    scenario: Scenario,
    name: str,
    make: Callable,
    args: argparse.Namespace,
    safety_filter: bool | None,
    video: Path | None,
) -> dict:
    """Controller ``name`` (constructor ``make``) over the scenario's trials: the evaluation's results, with the
    safety filter and command pipeline it ran with and its wall time."""
    from hybrid_transport.evaluation.episodes import evaluate

    started = time.perf_counter()
    result = evaluate(
        scenario, make, trials=args.trials, safety_filter=safety_filter, video_path=video,
        video_episodes=_video_episodes(scenario, args), description=name,
    )
    result["safety_filter"] = scenario.safety_filter.enabled if safety_filter is None else safety_filter
    result["command_filters"] = scenario.command_filters.enabled
    result["wall_s"] = time.perf_counter() - started
    return result


def report_results(results: dict, out: Path | None, as_json: bool) -> int:
    """Write ``results.json`` and ``results.png`` into ``out`` (if given) as one set, atomically
    (:func:`~hybrid_transport.results_writing.write_together`); print JSON or the table."""
    from hybrid_transport.evaluation.episodes import format_table
    from hybrid_transport.evaluation.plots import plot_results

    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_together(out, {"results.json": lambda path: path.write_text(json.dumps(results, indent=2)),
                             "results.png": lambda path: plot_results(results, path)})
    if as_json:
        print(json.dumps(results))
    else:
        print(format_table(results))
        if out is not None:
            print(f"\nwrote {out / 'results.json'} and {out / 'results.png'}", file=sys.stderr)
    return 0
