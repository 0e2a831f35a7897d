"""Evaluate a trained policy (paper protocol).

``hybrid-transport evaluate CHECKPOINT --scenario S`` evaluates a trained policy with the paper's protocol
(:mod:`learning.runs.policy_evaluation`): per-object success over the scenario's trials, failure types, on
evaluation seeds that the command checks are disjoint from the checkpoint's training seeds; ``--privilege
prior|contact`` gives a policy that reads privileged information the prior E[p] instead of the true p, throughout
or until a hand probes the object. The evaluation results name the checkpoint relative to the repository and carry
its provenance and the evaluation's own (:mod:`learning.runs.provenance`). It prints a per-object table, or the
JSON with ``--json``; ``--out`` also writes ``results.json`` and ``results.png``.
"""

from __future__ import annotations

import argparse
import contextlib
import sys

from hybrid_transport.cli.evaluation_options import check_trials, report_results
from hybrid_transport.config.scenario import load_scenario, without_command_filters
from hybrid_transport.config.schema import InputError
from hybrid_transport.output_dir import prepare_output_dir, resolve_output_dir
from hybrid_transport.results_writing import results_lock
from learning.runs.policy_evaluation import PRIVILEGE_MODES, check_policy, evaluate_checked


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="policy checkpoint (.pt) or run folder")
    parser.add_argument("--scenario", required=True, help="evaluation scenario, e.g. scenarios/eval_seen.toml")
    parser.add_argument("--trials", type=int, help="episodes per object (default: the scenario's)")
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--name", help="controller name in the results (default: the method's label)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random one-hot for unseen shapes")
    parser.add_argument("--out", help="also write results.json and results.png into this folder")
    parser.add_argument("--no-safety-filter", action="store_true")
    parser.add_argument("--no-command-filters", action="store_true",
                        help="the scenario's command pipeline off (chain, zones, emergency stop)")
    parser.add_argument("--privilege", default="true",
                        help="true, prior or contact: for a policy that reads privileged information p, the "
                             "episode's true p (default), "
                             "the prior E[p] over the scenario's objects throughout, or the prior until a hand "
                             "probes the object and the true p after (contact)")


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)  # a bad one raises InputError: one line and exit status 2
    if args.no_command_filters:
        scenario = without_command_filters(scenario)
    check_trials(args.trials)
    if not 0 <= args.seed < 2**32:
        raise InputError(f"option '--seed' = {args.seed}: allowed [0, {2**32 - 1}]")
    if args.privilege not in PRIVILEGE_MODES:
        raise InputError(f"option '--privilege' = {args.privilege}: allowed {', '.join(PRIVILEGE_MODES)}")
    if args.out is not None:  # an empty --out is refused, not taken for "no results files"
        resolve_output_dir(args.out, "option '--out'")
    try:
        policy = check_policy(args.checkpoint, scenario, name=args.name, seed=args.seed)
    except ValueError as error:
        raise InputError(f"argument 'checkpoint': {error}") from error
    if args.privilege != "true" and not policy.state["actor_spec"]["uses_priv"]:
        raise InputError(f"option '--privilege' = {args.privilege}: {policy.label} reads no privileged information")
    out = prepare_output_dir(args.out, "option '--out'") if args.out is not None else None
    with results_lock(out) if out is not None else contextlib.nullcontext():
        if out is not None:
            print(f"writing results to {out}", file=sys.stderr)
        results = evaluate_checked(policy, scenario, trials=args.trials,
                                   safety_filter=False if args.no_safety_filter else None, privilege=args.privilege)
        return report_results(results, out, args.json)
