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
import json
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hybrid_transport.cli.options import (
    add_checkpoint_option,
    add_json_option,
    add_no_progress_option,
    add_out_option,
    add_scenario_argument,
    add_trials_option,
)
from hybrid_transport.config.schema import InputError

if TYPE_CHECKING:
    from hybrid_transport.config.scenario import Scenario

#: the most episodes ``--video-episodes`` records: the upper bound of the scenario key ``output.video_episodes``
#: (:class:`~hybrid_transport.config.scenario.OutputSection`, checked equal by the tests)
MAX_VIDEO_EPISODES = 100
#: ``--video-episodes failures``: record failed episodes instead of the first ones
FAILURES = "failures"


@dataclass(frozen=True)
class VideoChoice:
    """Which episodes ``--video-episodes`` records: the first ``count`` (of the first object), or with ``failures``
    the first ``count`` failed ones (over the objects in order)."""

    count: int
    failures: bool = False


def video_choice(text: str) -> VideoChoice:
    """The argparse type of ``--video-episodes``: ``N``, ``failures`` or ``failures:N`` (module doc)."""
    head, _, count = text.partition(":")
    failures = head == FAILURES
    if failures and not count:
        return VideoChoice(MAX_VIDEO_EPISODES, True)
    try:
        value = int(count if failures else text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: allowed N (the first N episodes), {FAILURES} or {FAILURES}:N (the first N failed ones)"
        ) from None
    if not 1 <= value <= MAX_VIDEO_EPISODES:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed [1, {MAX_VIDEO_EPISODES}] episodes")
    return VideoChoice(value, failures)


def add_evaluation_options(parser: argparse.ArgumentParser) -> argparse._MutuallyExclusiveGroup:
    """The positional SCENARIO and the options of ``run`` and ``compare``; returns the mutually exclusive group of
    ``--no-safety-filter``, for a command's options that contradict it."""
    add_scenario_argument(parser)
    add_trials_option(parser, "episodes per object (default: the scenario's evaluation.trials)")
    add_json_option(parser, "print the results as one JSON object")
    add_out_option(parser, "folder the results are written into (default: the scenario's output.results_dir)")
    add_no_progress_option(parser)
    parser.add_argument("--video", action="store_true",
                        help="record annotated MP4s of the episodes --video-episodes picks")
    parser.add_argument(
        "--video-episodes", type=video_choice, metavar="N|failures[:N]",
        help="which episodes to record (implies --video): N, the first N episodes of the first object; "
             f"{FAILURES}, every failed episode (up to {MAX_VIDEO_EPISODES}, over all objects); {FAILURES}:N, the "
             "first N failed ones; default: the first output.video_episodes of the scenario",
    )
    safety_filter = parser.add_mutually_exclusive_group()
    safety_filter.add_argument("--no-safety-filter", action="store_true", help="run with the safety filter off")
    parser.add_argument("--no-command-filters", action="store_true",
                        help="run with the scenario's command pipeline off (chain, zones, emergency stop)")
    add_checkpoint_option(parser, "trained policy for the 'policy' controller (default: the scenario's "
                                  "controller.options_for.policy.checkpoint)")
    return safety_filter


def load_checked_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario file and the values of :func:`add_evaluation_options`, all checked."""
    from hybrid_transport.config.scenario import load_scenario, without_command_filters

    scenario = load_scenario(args.scenario)
    return without_command_filters(scenario) if args.no_command_filters else scenario


def check_checkpoint_used(names: list[str], args: argparse.Namespace, option: str) -> None:
    """Refuse ``--checkpoint`` when no controller the command runs is ``policy``: it would be ignored."""
    if args.checkpoint and "policy" not in names:
        raise InputError(f"option '--checkpoint' is for the 'policy' controller, which {option} = "
                         f"{','.join(names)!r} does not run: add policy or drop --checkpoint")


def _options(scenario: Scenario, name: str, args: argparse.Namespace) -> dict | None:
    """The scenario's options for ``name`` with ``--checkpoint`` (a path from the working directory) in place of its
    checkpoint; None (the scenario's, paths from its folder: controllers.registry.scenario_options) without one."""
    if name == "policy" and args.checkpoint:
        return {**scenario.controller.options_of(name), "checkpoint": args.checkpoint}
    return None


def _video_choice(scenario: Scenario, args: argparse.Namespace) -> VideoChoice:
    return args.video_episodes or VideoChoice(max(1, scenario.output.video_episodes))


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
    from hybrid_transport.output_dir import prepare_output_dir
    from hybrid_transport.results_writing import results_lock

    if args.out is not None:  # an empty --out is refused, not taken for "the scenario's"
        out = prepare_output_dir(args.out, "option '--out'")
    else:
        out = prepare_output_dir(scenario.output.results_dir, f"{scenario.source}: scenario key 'output.results_dir'")
    with results_lock(out):
        print(f"writing results to {out}", file=sys.stderr)
        yield out


def video_path(scenario: Scenario, args: argparse.Namespace, out: Path, name: str) -> Path | None:
    """Where controller ``name``'s episodes are recorded (failed ones beside it, named after their object), or None
    when the command records none."""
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
    choice = _video_choice(scenario, args)
    result = evaluate(
        scenario, make, trials=args.trials, safety_filter=safety_filter, video_path=video,
        video_episodes=choice.count, video_failures=choice.failures, description=name,
        progress=not args.no_progress,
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
    from hybrid_transport.results_writing import write_together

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
