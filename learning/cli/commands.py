"""``hybrid-transport train``, ``evaluate`` and ``plot-training``: the learning side of the command line.

``train EXPERIMENT [--method M] [--seed K] [--out DIR] [--set section.key=value ...]`` trains (or resumes) one
run of an experiment file (:mod:`learning.runs.experiment`) in a run folder (default
``runs/<experiment>/<method>_seed<K>``; layout in :mod:`learning.runs.checkpoints`, stages in :mod:`learning.dereco.stages`).
Rerunning the same command after a kill continues from the last checkpoint; for DeReCo, from the last finished
stage. A bad experiment file or override is refused before anything runs, naming the key. ``evaluate CHECKPOINT --scenario S`` evaluates a trained policy with the paper's protocol: per-object
success over the scenario's trials, failure types, on evaluation seeds that the command checks are disjoint
from the checkpoint's training seeds; ``--privilege prior|contact`` gives a policy that reads privileged information
the prior E[p] instead of the true p, throughout or until a hand probes the object. ``plot-training RUN...`` draws learning curves (and, given evaluation
JSON files, the success table and the failure-type bars). The evaluation results name the checkpoint relative
to the repository and carry its provenance and the evaluation's own (:mod:`learning.runs.provenance`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from hybrid_transport.machine_limits import ENVS_PER_CPU, cpu_count, max_envs
from hybrid_transport.output_dir import prepare_output_dir, resolve_output_dir
from hybrid_transport.config.scenario import Scenario, load_scenario, without_command_filters
from hybrid_transport.config.schema import InputError
from learning.dereco.methods import METHODS

#: torch intra-op threads of the train command. The environment's physics already runs on 2 MuJoCo threads and
#: its safety filter in this Python thread; the networks (128 units) are small. Measured on the train scenario
#: (32 envs) with the machine otherwise idle, 2 torch threads make an update 0.19-0.24 s instead of 0.30-0.39 s
#: (5-10 % of an iteration) and rollouts no faster (0.94-1.26 s against 1.05-1.07 s per 3200 steps). With other
#: jobs on the 2 cores, a second thread turns into a loss: fitting a stage-2 encoder took 2.6 s with 2 threads
#: against 1.1 s with 1, the tiny three-stage run of tests/test_stages.py 14 s against 2 s. One thread it is.
TRAIN_TORCH_THREADS = 1
#: what ``evaluate --privilege`` gives a policy that reads p (:func:`evaluate_checked`)
PRIVILEGE_MODES = ("true", "prior", "contact")


def add_learning_commands(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train a MARL method (DeReCo or a baseline) from an experiment "
                                               "file; resumable")
    train.add_argument("experiment", help="experiment TOML file, e.g. scenarios/experiments/dereco.toml")
    train.add_argument("--method", choices=list(METHODS), help="default: the experiment's, if it lists one")
    train.add_argument("--seed", type=int, help="run seed (default: the experiment's, if it lists one)")
    train.add_argument("--out", help="run folder (default: runs/<experiment>/<method>_seed<seed>)")
    train.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides",
                       help="override an experiment setting, e.g. --set mappo.actor_lr=3e-4 (repeatable)")
    train.add_argument("--no-progress", action="store_true", help="no progress bars")
    train.set_defaults(func=_cmd_train)

    evaluate = subparsers.add_parser("evaluate", help="evaluate a trained policy (paper protocol)")
    evaluate.add_argument("checkpoint", help="policy checkpoint (.pt) or run folder")
    evaluate.add_argument("--scenario", required=True, help="evaluation scenario, e.g. scenarios/eval_seen.toml")
    evaluate.add_argument("--trials", type=int, help="episodes per object (default: the scenario's)")
    evaluate.add_argument("--json", action="store_true", help="print the results as one JSON object")
    evaluate.add_argument("--name", help="controller name in the results (default: the method's label)")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the random one-hot for unseen shapes")
    evaluate.add_argument("--out", help="also write results.json and results.png into this folder")
    evaluate.add_argument("--no-safety-filter", action="store_true")
    evaluate.add_argument("--no-command-filters", action="store_true",
                          help="the scenario's command pipeline off (chain, zones, emergency stop)")
    evaluate.add_argument("--privilege", default="true",
                          help="true, prior or contact: for a policy that reads privileged information p, the "
                               "episode's true p (default), "
                               "the prior E[p] over the scenario's objects throughout, or the prior until a hand "
                               "probes the object and the true p after (contact)")
    evaluate.set_defaults(func=_cmd_evaluate)

    plot = subparsers.add_parser("plot-training", help="learning curves, success table and failure bars")
    plot.add_argument("runs", nargs="+", help="run folders (grouped by method; seeds give the spread)")
    plot.add_argument("--out", required=True, help="folder for the PNG files")
    plot.add_argument("--results", nargs="*", default=[], help="evaluate --json outputs for the table and bars")
    plot.add_argument("--x", default="env_steps", choices=("env_steps", "total_env_steps", "wall_time_s"))
    plot.add_argument("--smooth", type=int, default=10, help="moving-average window in iterations")
    plot.set_defaults(func=_cmd_plot)

    from learning.diagnostics.belief import add_belief_command
    from learning.diagnostics.encoder import add_probe_command
    from learning.diagnostics.object import add_object_probe_command
    from learning.cli.sweep import add_sweep_command

    add_sweep_command(subparsers)
    add_probe_command(subparsers)
    add_object_probe_command(subparsers)
    add_belief_command(subparsers)


def _scenario(path: str) -> Scenario:
    """The scenario file, checked (a bad one raises InputError: one line and exit status 2)."""
    return load_scenario(path)


def _only(values: tuple, given: Any, option: str) -> Any:
    if given is not None:
        return given
    if len(values) != 1:
        raise InputError(f"option '{option}': the experiment lists {list(values)}, choose one")
    return values[0]


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from learning.runs.experiment import load_experiment
    from learning.runs.seeds import MAX_RUN_SEED
    from learning.dereco.stages import train

    torch.set_num_threads(TRAIN_TORCH_THREADS)
    experiment = load_experiment(args.experiment, args.overrides)  # ExperimentError is an InputError
    scenario = experiment.load_scenario()
    method = _only(experiment.methods, args.method, "--method")
    seed = _only(experiment.seeds, args.seed, "--seed")
    if not 0 <= seed <= MAX_RUN_SEED:
        raise InputError(f"option '--seed' = {seed}: allowed [0, {MAX_RUN_SEED}]")
    if experiment.budget.num_envs > max_envs():
        raise InputError(f"experiment key 'budget.num_envs' = {experiment.budget.num_envs} is more than this "
                         f"machine steps at a useful rate: allowed [0, {max_envs()}] ({ENVS_PER_CPU} per CPU, "
                         f"{cpu_count()} CPUs)")
    out = resolve_output_dir(args.out or f"runs/{experiment.name}/{method}_seed{seed}", "option '--out'")
    try:
        policy = train(scenario, experiment, out, method=method, seed=seed, progress=not args.no_progress)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    print(f"trained policy: {policy}")
    return 0


def seed_overlap(scenario: Scenario, seed_ranges: Sequence[Sequence[int]]) -> list[int]:
    """The scenario's per-object evaluation seeds (see hybrid_transport.evaluation.episodes) inside a training range."""
    seeds = [scenario.evaluation.object_seed(index) for index in range(len(scenario.objects.names))]
    return [s for s in seeds if any(low <= s < high for low, high in seed_ranges)]


class CheckedPolicy(NamedTuple):
    """A policy checkpoint loaded and checked against a scenario (see :func:`check_policy`)."""

    path: Path
    state: dict[str, Any]
    label: str
    seed: int


def check_policy(checkpoint: str | Path, scenario: Scenario, *, name: str | None = None,
                 seed: int = 0) -> CheckedPolicy:
    """Load ``checkpoint`` and check it against ``scenario`` (evaluation seeds unused in training, the same
    one-hot shapes); ValueError saying what is wrong, before anything runs."""
    from learning.runs.checkpoints import load_checkpoint, resolve_policy_path
    from learning.policy_controller import PolicyController

    path = resolve_policy_path(checkpoint)
    state = load_checkpoint(path)
    overlap = seed_overlap(scenario, state.get("training_seed_ranges", []))
    if overlap:
        raise ValueError(f"evaluation seeds {overlap} of scenario '{scenario.name}' were used in training: "
                         "choose another evaluation.seed")
    probe = PolicyController(state, seed=seed, name=name)
    probe.check_scenario(scenario)
    return CheckedPolicy(path, state, probe.name, seed)


def scenario_prior(scenario: Scenario) -> np.ndarray:
    """E[p] over ``scenario``'s objects and ranges (:func:`learning.dereco.delayed_privilege.prior_privileged_information`)."""
    from hybrid_transport.task.env import TransportEnv
    from learning.dereco.delayed_privilege import prior_privileged_information

    with TransportEnv(scenario, num_envs=1) as env:
        return prior_privileged_information(env)


def evaluate_checked(policy: CheckedPolicy, scenario: Scenario, *, trials: int | None = None,
                     safety_filter: bool | None = None, privilege: str = "true") -> dict:
    """Evaluate a checked policy on ``scenario``: ``{"scenario", "controllers": {label: results}}``. ``privilege``
    (:data:`PRIVILEGE_MODES`) is what a policy reading p is given: the true p, the scenario's prior E[p]
    (:class:`~learning.runs.held_out.FixedPrivController`) or the prior until a hand probes the object
    (:class:`~learning.runs.held_out.ContactRevealController`)."""
    from hybrid_transport.evaluation.episodes import evaluate
    from learning.runs.held_out import ContactRevealController, FixedPrivController
    from learning.policy_controller import PolicyController

    if privilege not in PRIVILEGE_MODES:
        raise ValueError(f"privilege must be one of {', '.join(PRIVILEGE_MODES)}, got {privilege!r}")
    if privilege != "true" and not policy.state["actor_spec"]["uses_priv"]:
        raise ValueError(f"privilege = {privilege!r} needs a policy that reads privileged information; "
                         f"{policy.label} reads none")
    prior = scenario_prior(scenario) if privilege != "true" else None

    def make() -> PolicyController:
        if privilege == "contact":
            return ContactRevealController(policy.state, prior, name=policy.label)
        if privilege == "prior":
            return FixedPrivController(policy.state, prior, name=policy.label)
        return PolicyController(policy.state, seed=policy.seed, name=policy.label)

    from learning.runs.provenance import provenance, repo_relative

    result = evaluate(scenario, make, trials=trials, safety_filter=safety_filter, description=policy.label)
    state = policy.state
    result.update(checkpoint=repo_relative(policy.path), method=state["method"], stage=state["stage"],
                  env_steps=int(state.get("total_env_steps", state.get("env_steps", 0))),
                  safety_filter=scenario.safety_filter.enabled if safety_filter is None else safety_filter,
                  command_filters=scenario.command_filters.enabled, privilege=privilege,
                  checkpoint_provenance=state.get("provenance"),
                  provenance=provenance(scenario_file=scenario.source or None))
    return {"scenario": scenario.name, "controllers": {policy.label: result}}


def evaluate_policy(checkpoint: str | Path, scenario: Scenario, *, trials: int | None = None,
                    name: str | None = None, seed: int = 0, safety_filter: bool | None = None,
                    privilege: str = "true") -> dict:
    """Evaluate a policy checkpoint on ``scenario``: :func:`check_policy`, then :func:`evaluate_checked`."""
    policy = check_policy(checkpoint, scenario, name=name, seed=seed)
    return evaluate_checked(policy, scenario, trials=trials, safety_filter=safety_filter, privilege=privilege)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from hybrid_transport.cli.run import check_trials, report_results

    scenario = _scenario(args.scenario)
    if args.no_command_filters:
        scenario = without_command_filters(scenario)
    check_trials(args.trials)
    if not 0 <= args.seed < 2**32:
        raise InputError(f"option '--seed' = {args.seed}: allowed [0, {2**32 - 1}]")
    if args.privilege not in PRIVILEGE_MODES:
        raise InputError(f"option '--privilege' = {args.privilege}: allowed {', '.join(PRIVILEGE_MODES)}")
    if args.out:
        resolve_output_dir(args.out, "option '--out'")
    try:
        policy = check_policy(args.checkpoint, scenario, name=args.name, seed=args.seed)
    except ValueError as error:
        raise InputError(f"argument 'checkpoint': {error}") from error
    out = prepare_output_dir(args.out, "option '--out'") if args.out else None
    if out is not None:
        print(f"writing results to {out}", file=sys.stderr)
    if args.privilege != "true" and not policy.state["actor_spec"]["uses_priv"]:
        raise InputError(f"option '--privilege' = {args.privilege}: {policy.label} reads no privileged information")
    results = evaluate_checked(policy, scenario, trials=args.trials,
                               safety_filter=False if args.no_safety_filter else None, privilege=args.privilege)
    return report_results(results, out, args.json)


def _cmd_plot(args: argparse.Namespace) -> int:
    from learning.experiments.plots import (
        load_results,
        plot_failure_bars,
        plot_learning_curves,
        plot_success_table,
        run_curves,
        success_table_markdown,
    )

    out = Path(args.out)
    try:
        curves = run_curves([Path(r) for r in args.runs], x=args.x)
        written = [plot_learning_curves(curves, out / "tracking_reward.png", x_label=args.x, smooth=args.smooth)]
        runs = [Path(r) for r in args.runs]
        for column_name, file_name in (("success", "training_success.png"), ("mean_reward", "mean_reward.png"),
                                       ("fail_grasp_lift", "never_lifted.png")):
            written.append(plot_learning_curves(run_curves(runs, x=args.x, y=column_name), out / file_name,
                                                x_label=args.x, y_label=column_name.replace("_", " "),
                                                smooth=args.smooth))
        if args.results:
            results = load_results([Path(r) for r in args.results])
            written.append(plot_success_table(results, out / "success_table.png"))
            (out / "success_table.md").write_text(success_table_markdown(results) + "\n")
            written.append(out / "success_table.md")
            written.append(plot_failure_bars(results, out / "failure_types.png"))
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    for path in written:
        print(path, file=sys.stderr)
    return 0
