"""Which training object a DeReCo student's encoder takes each object for, step by step.

``hybrid-transport probe-belief SCENARIO --checkpoint RUN`` runs each DeReCo run's student (``--checkpoint``,
repeatable: a run folder holding policy.pt, stage1.pt and experiment.toml, or its policy.pt) on the first
``--trials`` evaluation episodes of each of the scenario's objects and, at every step, finds the training shape
whose teacher embedding is nearest to the student's encoder output: its belief. It reports the share of steps
believing each shape before contact and after, writes ``belief.json`` and ``belief.png``
(:mod:`learning.diagnostics.belief`) and prints the shares.

A student trained with the object descriptor as privileged information (``objects.privileged = "descriptor"``)
reads the object out as 12 physical quantities, not as a class: for such runs the probe compares that estimate with
the true descriptor and the training prior instead, and says which reference (the true object or a training shape)
the late estimate lies nearest (:mod:`learning.diagnostics.descriptor_estimate`; ``descriptor.json`` and one
``descriptor_RUN.png`` per run). One call probes runs of one mode.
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
    descriptor = descriptor_mode(runs)
    path = prepare_output_dir(output_dir_or_fresh(args.out, "probe-belief", Path(args.scenario).stem),
                              "option '--out'")
    print(f"writing results to {path}", file=sys.stderr)
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    if descriptor:
        return _probe_descriptors(scenario, runs, path, args)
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


def descriptor_mode(runs: dict[str, Path]) -> bool:
    """Whether the runs were trained with the descriptor p (True) or the one-hot (False); one mode per call."""
    from hybrid_transport.config.schema import InputError
    from learning.runs.experiment import load_experiment

    modes = {label: load_experiment(run / "experiment.toml").load_scenario().objects.privileged
             for label, run in runs.items()}
    if len(set(modes.values())) > 1:
        listed = ", ".join(f"{label} ({mode})" for label, mode in modes.items())
        raise InputError(f"option '--checkpoint': the runs read different privileged information ({listed}); "
                         "probe one-hot and descriptor runs in separate calls")
    return next(iter(modes.values())) == "descriptor"


def _probe_descriptors(scenario, runs: dict[str, Path], path: Path, args: argparse.Namespace) -> int:
    """probe-belief for descriptor-mode students (module doc)."""
    from learning.diagnostics.descriptor_estimate import (
        REPORT_FILE,
        plot_descriptor_estimates,
        probe_descriptor_estimates,
    )

    report = {"scenario": scenario.name, "runs": {
        label: probe_descriptor_estimates(scenario, run, args.trials, progress=not args.no_progress)
        for label, run in runs.items()}}
    (path / REPORT_FILE).write_text(json.dumps(report, indent=1) + "\n")
    for label, entry in report["runs"].items():
        plot_descriptor_estimates(entry, path / f"descriptor_{label}.png")
    if args.json:
        print(json.dumps(report))
    else:
        summary = {label: {name: entry["late_nearest_reference"] for name, entry in run["objects"].items()}
                   for label, run in report["runs"].items()}
        print(json.dumps(summary, indent=1))
    return 0
