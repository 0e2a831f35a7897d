"""Compare controllers (safety filter on and off) on paired trials.

``hybrid-transport compare SCENARIO --controllers A,B`` evaluates several controllers on the same paired trials,
each with the safety filter on and off (keyed ``NAME:filter_off`` and labelled ``NAME (filter off)``,
:mod:`hybrid_transport.evaluation.results_document`), or only on (``--filter-on-only``) or
only off (``--no-safety-filter``), and writes ``results.json``, ``results.png`` and, with ``--video`` or
``output.video``, the filter-on runs' annotated MP4s (the filter-off runs' with ``--no-safety-filter``) into the
scenario's results directory. It prints a per-object table, or the JSON with ``--json``. Everything the command
reads is checked before the first episode (:mod:`hybrid_transport.cli.evaluation_options`); a bad input is one
line naming the file and key, and exit status 2.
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
from hybrid_transport.config.schema import InputError

EXAMPLE = "hybrid-transport compare scenarios/eval_seen.toml --controllers scripted,mpc --trials 4"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    safety_filter = add_evaluation_options(parser)
    parser.add_argument("--controllers", required=True, help="comma-separated controller names, e.g. scripted,mpc")
    safety_filter.add_argument("--filter-on-only", action="store_true", help="skip the safety-filter-off runs")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.evaluation.results_document import results_document, run_entry

    scenario = load_checked_scenario(args)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    if not names:
        raise InputError(
            f"option '--controllers' = {args.controllers!r} names no controller: allowed a comma-separated list"
        )
    check_checkpoint_used(names, args, "--controllers")
    factories = controller_factories(scenario, names, "--controllers", args)
    runs = []
    with results_dir(scenario, args) as out:
        for name, make in factories.items():
            video = video_path(scenario, args, out, name)
            if not args.no_safety_filter:
                runs.append(run_entry(name, evaluate_controller(scenario, name, make, args, True, video)))
            if not args.filter_on_only:
                runs.append(run_entry(name, evaluate_controller(
                    scenario, name, make, args, False, video if args.no_safety_filter else None)))
        return report_results(results_document(scenario, runs, sys.argv), out, args.json)
