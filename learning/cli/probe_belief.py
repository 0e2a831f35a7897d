"""Which training object a DeReCo student's encoder takes each object for, step by step.

``hybrid-transport probe-belief SCENARIO --checkpoint RUN`` runs each DeReCo run's student (``--checkpoint``,
repeatable: a run folder holding policy.pt, stage1.pt and experiment.toml, or its policy.pt) on the first
``--trials`` evaluation episodes of each of the scenario's objects and, at every step, finds the training shape
whose teacher embedding is nearest to the student's encoder output: its belief. It reports the share of steps
believing each shape before contact and after, writes ``belief.json`` and ``belief.png``
(:mod:`learning.diagnostics.belief`) and prints the shares.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hybrid_transport.cli.options import (
    add_checkpoint_option,
    add_json_option,
    add_no_progress_option,
    add_out_option,
    add_scenario_argument,
    add_trials_option,
    check_scenario_argument,
    output_dir_or_fresh,
)

EXAMPLE = ("hybrid-transport probe-belief scenarios/eval_unseen.toml --checkpoint checkpoints/table1/dereco_seed0 "
           "--trials 4")
#: the default of ``--trials``: :data:`learning.diagnostics.belief.DEFAULT_EPISODES`
DEFAULT_TRIALS = 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser, "scenario whose objects and evaluation episodes are probed")
    add_checkpoint_option(parser, "a DeReCo run folder (or its policy.pt), labelled by the folder's name; "
                                  "repeatable", required=True, repeatable=True, metavar="RUN")
    add_trials_option(parser, "episodes per object and run", default=DEFAULT_TRIALS)
    add_out_option(parser, "folder for belief.json and belief.png (default: a fresh runs/probe-belief-SCENARIO)")
    add_json_option(parser, "print the whole report as one JSON object (default: the shares)")
    add_no_progress_option(parser)


def run(args: argparse.Namespace) -> int:
    import torch

    from hybrid_transport.config.scenario import load_scenario
    from hybrid_transport.output_dir import prepare_output_dir
    from learning.diagnostics.belief import PLOT_FILE, REPORT_FILE, check_belief_runs, plot_beliefs, probe_beliefs
    from learning.runs.experiment import TRAIN_TORCH_THREADS

    check_scenario_argument(args.scenario, "probe-belief")
    scenario = load_scenario(args.scenario)
    runs = check_belief_runs(args.checkpoint)
    path = prepare_output_dir(output_dir_or_fresh(args.out, "probe-belief", Path(args.scenario).stem),
                              "option '--out'")
    print(f"writing results to {path}", file=sys.stderr)
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    report = probe_beliefs(scenario, runs, args.trials, progress=not args.no_progress)
    (path / REPORT_FILE).write_text(json.dumps(report, indent=1) + "\n")
    plot_beliefs(report, path / PLOT_FILE)
    if args.json:
        print(json.dumps(report))
    else:
        summary = {label: {name: {"early": entry["early"], "late": entry["late"]}
                           for name, entry in run["objects"].items()} for label, run in report["runs"].items()}
        print(json.dumps(summary, indent=1))
    return 0
