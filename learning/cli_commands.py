"""``hybrid-transport train``, ``evaluate`` and ``plot-training``: the learning side of the command line.

``train EXPERIMENT [--method M] [--seed K] [--out DIR] [--set section.key=value ...]`` trains (or resumes) one
run of an experiment file (:mod:`learning.experiment`) in a run folder (default
``runs/<experiment>/<method>_seed<K>``; layout in :mod:`learning.checkpoints`, stages in :mod:`learning.stages`).
Rerunning the same command after a kill continues from the last checkpoint; for DeReCo, from the last finished
stage. The evaluation results name the checkpoint relative to the repository and carry its provenance and
the evaluation's own (:mod:`learning.provenance`). ``evaluate CHECKPOINT --scenario S`` evaluates a trained policy with the paper's protocol: per-object
success over the scenario's trials, failure types, on evaluation seeds that the command checks are disjoint
from the checkpoint's training seeds. ``plot-training RUN...`` draws learning curves (and, given evaluation
JSON files, the success table and the failure-type bars).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybrid_transport.scenario import Scenario, ScenarioError, load_scenario
from learning.methods import METHODS

#: torch intra-op threads of the train command. The environment's physics already runs on 2 MuJoCo threads and
#: its safety filter in this Python thread; the networks (128 units) are small. Measured on the train scenario
#: (32 envs) with the machine otherwise idle, 2 torch threads make an update 0.19-0.24 s instead of 0.30-0.39 s
#: (5-10 % of an iteration) and rollouts no faster (0.94-1.26 s against 1.05-1.07 s per 3200 steps). With other
#: jobs on the 2 cores, a second thread turns into a loss: fitting a stage-2 encoder took 2.6 s with 2 threads
#: against 1.1 s with 1, the tiny three-stage run of tests/test_stages.py 14 s against 2 s. One thread it is.
TRAIN_TORCH_THREADS = 1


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
    evaluate.set_defaults(func=_cmd_evaluate)

    plot = subparsers.add_parser("plot-training", help="learning curves, success table and failure bars")
    plot.add_argument("runs", nargs="+", help="run folders (grouped by method; seeds give the spread)")
    plot.add_argument("--out", required=True, help="folder for the PNG files")
    plot.add_argument("--results", nargs="*", default=[], help="evaluate --json outputs for the table and bars")
    plot.add_argument("--x", default="env_steps", choices=("env_steps", "total_env_steps", "wall_time_s"))
    plot.add_argument("--smooth", type=int, default=10, help="moving-average window in iterations")
    plot.set_defaults(func=_cmd_plot)


def _scenario(path: str) -> Scenario:
    try:
        return load_scenario(path)
    except ScenarioError as error:
        raise SystemExit(f"error: {error}") from error


def _only(values: tuple, given: Any, option: str) -> Any:
    if given is not None:
        return given
    if len(values) != 1:
        raise SystemExit(f"error: the experiment lists {list(values)}: choose one with {option}")
    return values[0]


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from learning.experiment import load_experiment
    from learning.stages import train

    torch.set_num_threads(TRAIN_TORCH_THREADS)
    try:
        experiment = load_experiment(args.experiment, args.overrides)
        scenario = experiment.load_scenario()
    except ScenarioError as error:
        raise SystemExit(f"error: {error}") from error
    method = _only(experiment.methods, args.method, "--method")
    seed = _only(experiment.seeds, args.seed, "--seed")
    out = Path(args.out or f"runs/{experiment.name}/{method}_seed{seed}")
    try:
        policy = train(scenario, experiment, out, method=method, seed=seed, progress=not args.no_progress)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    print(f"trained policy: {policy}")
    return 0


def seed_overlap(scenario: Scenario, seed_ranges: Sequence[Sequence[int]]) -> list[int]:
    """The scenario's per-object evaluation seeds (see hybrid_transport.evaluation) inside a training range."""
    seeds = [scenario.evaluation.seed + 1009 * index for index in range(len(scenario.objects.names))]
    return [s for s in seeds if any(low <= s < high for low, high in seed_ranges)]


def evaluate_policy(checkpoint: str | Path, scenario: Scenario, *, trials: int | None = None,
                    name: str | None = None, seed: int = 0, safety_filter: bool | None = None) -> dict:
    """Evaluate a policy checkpoint on ``scenario``: ``{"scenario", "controllers": {name: results}}``."""
    from hybrid_transport.evaluation import evaluate
    from learning.checkpoints import load_checkpoint, resolve_policy_path
    from learning.policy_controller import PolicyController
    from learning.provenance import provenance, repo_relative

    path = resolve_policy_path(checkpoint)
    state = load_checkpoint(path)
    overlap = seed_overlap(scenario, state.get("training_seed_ranges", []))
    if overlap:
        raise ValueError(f"evaluation seeds {overlap} of scenario '{scenario.name}' were used in training: "
                         "choose another evaluation.seed")
    probe = PolicyController(state, seed=seed, name=name)
    probe.check_scenario(scenario)
    label = probe.name

    def make() -> PolicyController:
        return PolicyController(state, seed=seed, name=label)

    result = evaluate(scenario, make, trials=trials, safety_filter=safety_filter, description=label)
    result.update(checkpoint=repo_relative(path), method=state["method"], stage=state["stage"],
                  env_steps=int(state.get("total_env_steps", state.get("env_steps", 0))),
                  safety_filter=scenario.safety_filter.enabled if safety_filter is None else safety_filter,
                  checkpoint_provenance=state.get("provenance"),
                  provenance=provenance(scenario_file=scenario.source or None))
    return {"scenario": scenario.name, "controllers": {label: result}}


def _cmd_evaluate(args: argparse.Namespace) -> int:
    scenario = _scenario(args.scenario)
    if args.trials is not None and args.trials < 1:
        raise SystemExit(f"error: --trials must be >= 1, got {args.trials}")
    try:
        results = evaluate_policy(args.checkpoint, scenario, trials=args.trials, name=args.name, seed=args.seed,
                                  safety_filter=False if args.no_safety_filter else None)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    from hybrid_transport.run_commands import report_results

    return report_results(results, Path(args.out) if args.out else None, args.json)


def _cmd_plot(args: argparse.Namespace) -> int:
    from learning.plots import (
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
