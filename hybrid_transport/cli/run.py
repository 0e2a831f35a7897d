"""Evaluate a scenario's controller over its trials.

``hybrid-transport run SCENARIO`` evaluates the scenario's controller (or ``--controller``) over its trials and
writes ``results.json``, ``results.png`` and, with ``--video`` or ``output.video``, annotated MP4s of the episodes
``--video-episodes`` picks (the first ``output.video_episodes`` by default, or the failed ones) into the
scenario's results directory (:mod:`hybrid_transport.evaluation.video`). It prints a per-object table, or the
JSON with ``--json``. Everything the command reads is checked before the first episode
(:mod:`hybrid_transport.cli.evaluation_options`); a bad input is one line naming the file and key, and exit
status 2.
"""

from __future__ import annotations

import argparse
import sys

from hybrid_transport.cli.evaluation_options import (
    add_evaluation_options,
    check_checkpoint_used,
    controller_factories,
    evaluate_controller,
    load_checked_scenario,
    report_results,
    results_dir,
    video_path,
)

EXAMPLE = "hybrid-transport run scenarios/quickstart.toml --controller policy --trials 1"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_evaluation_options(parser)
    parser.add_argument("--controller", help="controller name (default: the scenario's controller.name)")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.evaluation.results_document import results_document, run_entry

    scenario = load_checked_scenario(args)
    name = args.controller or scenario.controller.name
    check_checkpoint_used([name], args, "--controller")
    make = controller_factories(scenario, [name], "--controller", args)[name]
    safety = False if args.no_safety_filter else None
    with results_dir(scenario, args) as out:
        result = evaluate_controller(scenario, name, make, args, safety, video_path(scenario, args, out, name))
        return report_results(results_document(scenario, [run_entry(name, result)], sys.argv), out, args.json)
