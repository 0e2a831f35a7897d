"""Evaluate a trained policy (paper protocol).

``hybrid-transport evaluate SCENARIO --checkpoint P`` evaluates a trained policy with the paper's protocol
(:mod:`learning.runs.policy_evaluation`): per-object success over the scenario's trials, failure types, on
evaluation seeds that the command checks are disjoint from the checkpoint's training seeds; ``--privilege
prior|contact`` gives a policy that reads privileged information the prior E[p] instead of the true p, throughout
or until a hand probes the object. The evaluation results name the checkpoint relative to the repository and carry
its provenance and the evaluation's own (:mod:`hybrid_transport.provenance`). It prints a per-object table, or the
JSON with ``--json``; ``--out`` also writes ``results.json`` and ``results.png``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from hybrid_transport.cli.options import (
    add_checkpoint_option,
    add_json_option,
    add_no_progress_option,
    add_out_option,
    add_scenario_argument,
    add_trials_option,
    check_scenario_argument,
    int_in,
)
from hybrid_transport.config.schema import InputError

EXAMPLE = "hybrid-transport evaluate scenarios/eval_seen.toml --checkpoint checkpoints/table1/dereco_seed0 --trials 4"
#: ``--privilege``'s choices: :data:`learning.runs.policy_evaluation.PRIVILEGE_MODES`
PRIVILEGE_CHOICES = ("true", "prior", "contact")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_argument(parser, "evaluation scenario, e.g. scenarios/eval_seen.toml")
    add_checkpoint_option(parser, "policy checkpoint (.pt) or run folder", required=True)
    add_trials_option(parser, "episodes per object (default: the scenario's evaluation.trials)")
    add_json_option(parser, "print the results as one JSON object")
    add_out_option(parser, "folder results.json and results.png are written into (default: none written)")
    add_no_progress_option(parser)
    parser.add_argument("--name", help="controller name in the results (default: the method's label)")
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0,
                        help="seed of the random one-hot for unseen shapes")
    parser.add_argument("--no-safety-filter", action="store_true", help="run with the safety filter off")
    parser.add_argument("--no-command-filters", action="store_true",
                        help="run with the scenario's command pipeline off (chain, zones, emergency stop)")
    parser.add_argument("--privilege", default="true", choices=PRIVILEGE_CHOICES,
                        help="for a policy that reads privileged information p: the episode's true p, the prior "
                             "E[p] over the scenario's objects throughout, or the prior until a hand probes the "
                             "object and the true p after (contact)")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.cli.evaluation_options import report_results
    from hybrid_transport.config.scenario import load_scenario, without_command_filters
    from hybrid_transport.output_dir import prepare_output_dir, resolve_output_dir
    from hybrid_transport.results_writing import results_lock
    from learning.runs.policy_evaluation import check_policy, evaluate_checked

    check_scenario_argument(args.scenario, "evaluate")
    scenario = load_scenario(args.scenario)  # a bad one raises InputError: one line and exit status 2
    if args.no_command_filters:
        scenario = without_command_filters(scenario)
    if args.out is not None:  # an empty --out is refused, not taken for "no results files"
        resolve_output_dir(args.out, "option '--out'")
    try:
        policy = check_policy(args.checkpoint, scenario, name=args.name, seed=args.seed)
    except ValueError as error:
        raise InputError(f"option '--checkpoint' = {args.checkpoint!r}: {error}") from error
    if args.privilege != "true" and not policy.state["actor_spec"]["uses_priv"]:
        raise InputError(f"option '--privilege' = {args.privilege}: {policy.label} reads no privileged information")
    out = prepare_output_dir(args.out, "option '--out'") if args.out is not None else None
    with results_lock(out) if out is not None else contextlib.nullcontext():
        if out is not None:
            print(f"writing results to {out}", file=sys.stderr)
        results = evaluate_checked(policy, scenario, trials=args.trials,
                                   safety_filter=False if args.no_safety_filter else None, privilege=args.privilege,
                                   progress=not args.no_progress, command=sys.argv)
        return report_results(results, out, args.json)
