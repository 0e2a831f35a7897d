"""How much of the object a trained actor's features hold (a linear probe, any method).

``hybrid-transport probe-object SCENARIO --checkpoint P`` runs the policy on the first ``--trials`` evaluation
episodes of each of the scenario's objects, records its actor's features at every step, and fits a linear
(ridge) read-out of the object's identity, mass and friction from them on half of the episodes, scored on the
other half: 0 is a perfect read-out, 1 no information (the trivial predictor), over all steps, the first
``--early-steps`` (before contact) and the rest. It writes ``object_probe.json`` and ``object_probe.png``
(:mod:`learning.diagnostics.object`) and prints the scores.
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
    int_in,
    output_dir_or_fresh,
)
from hybrid_transport.config.schema import InputError

EXAMPLE = ("hybrid-transport probe-object scenarios/eval_seen.toml --checkpoint checkpoints/table1/dereco_seed0 "
           "--trials 8")
#: the defaults of ``--trials`` and ``--seed``: those of :func:`learning.diagnostics.object.probe_policy`
DEFAULT_TRIALS = 32
DEFAULT_SEED = 20261215


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser, "scenario whose objects are probed, e.g. scenarios/eval_seen.toml")
    add_checkpoint_option(parser, "policy checkpoint (.pt) or run folder", required=True)
    add_trials_option(parser, "episodes per object (half fit the read-out, half score it)", default=DEFAULT_TRIALS,
                      lo=2)
    parser.add_argument("--early-steps", type=int_in(1, 100_000), default=40, help="first steps reported apart")
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=DEFAULT_SEED, help="seed of the episodes")
    add_out_option(parser, "folder for object_probe.json and object_probe.png (default: a fresh "
                           "runs/probe-object-SCENARIO)")
    add_json_option(parser, "print the whole report as one JSON object (default: the scores)")
    add_no_progress_option(parser)


def run(args: argparse.Namespace) -> int:
    import torch

    from hybrid_transport.config.scenario import load_scenario
    from hybrid_transport.output_dir import prepare_output_dir
    from learning.diagnostics.object import probe_policy
    from learning.runs.checkpoints import resolve_policy_path
    from learning.runs.experiment import TRAIN_TORCH_THREADS

    check_scenario_argument(args.scenario, "probe-object")
    scenario = load_scenario(args.scenario)
    try:
        policy_path = resolve_policy_path(args.checkpoint)
    except ValueError as error:
        raise InputError(f"option '--checkpoint' = {args.checkpoint!r}: {error}") from error
    if not policy_path.is_file():
        raise InputError(f"option '--checkpoint' = {args.checkpoint!r}: no such checkpoint file or run folder")
    out = prepare_output_dir(output_dir_or_fresh(args.out, "probe-object", Path(args.scenario).stem),
                             "option '--out'")
    print(f"writing results to {out}", file=sys.stderr)
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    report = probe_policy(policy_path, scenario, out, episodes=args.trials, seed=args.seed,
                          early_steps=args.early_steps, progress=not args.no_progress)
    if args.json:
        print(json.dumps(report))
    else:
        print(json.dumps({key: report[key] for key in ("policy", "scenario", "loss_ratio_to_trivial")}, indent=1))
    return 0
