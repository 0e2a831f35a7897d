"""Train and evaluate an experiment's methods x seeds on Ray.

``hybrid-transport sweep EXPERIMENT`` trains and evaluates the experiment's (method x seed) grid. Each run is
:func:`learning.dereco.stages.run_experiment` (resumes from its checkpoints, skips when finished), then
:func:`learning.runs.checkpoints.compact_finished_run` (no latest or best-iterate files, no optimizer states: the
folder is what the repository ships), then the paper's evaluation of its shipped policy on the seen and the
unseen evaluation scenarios; :mod:`learning.experiments.sweep` runs the cells as Ray tasks and marks each finished
run with its results. Before the grid, the model-based controllers of ``--controllers`` (default all of them:
scripted, adaptive, estimated, mpc, oracle) are evaluated once on the same scenarios and trials, so every
policy and controller meets the same episodes (``<out>/model_based/<name>``). Then one aggregate over all
finished runs goes to ``<out>/aggregate/``:
``aggregate.json``, ``table.md`` (success, mean and 95 % confidence interval over seeds per object and method;
paired differences to ``--reference``; the controllers' rates), Table I's ``summary.json`` and ``table1.md``,
learning curves with their spread and failure bars. The run folders are ``<out>/<method>_seed<seed>``, the ones
``train`` uses, so a run started by ``train`` is continued by the sweep and the other way round.

    hybrid-transport sweep scenarios/experiments/dereco.toml              # embedded Ray, this machine's cores
    hybrid-transport sweep scenarios/experiments/dereco.toml --address auto   # a running Ray cluster
"""

from __future__ import annotations

import argparse
import functools
import json
import os
from pathlib import Path

from hybrid_transport.cli.options import (
    add_json_option,
    add_no_progress_option,
    add_out_option,
    add_trials_option,
    float_in,
    int_in,
)
from hybrid_transport.config.schema import InputError
from hybrid_transport.output_dir import check_output_dir
from hybrid_transport.paths import scenarios_dir

EXAMPLE = "hybrid-transport sweep scenarios/experiments/dereco.toml --num-cpus 2"

#: the model-based controllers a sweep can evaluate beside its policies
MODEL_BASED = ("scripted", "adaptive", "estimated", "mpc", "oracle")
#: the most logical CPUs ``--num-cpus`` and ``--cpus-per-run`` may name: Ray's CPUs are counters, not cores, so the
#: bound is only against typos (a thousand runs at once is beyond any machine this runs on)
MAX_RAY_CPUS = 1024


def train_and_evaluate(experiment_file: str, overrides: tuple[str, ...], evaluations: tuple[tuple[str, str], ...],
                       trials: int | None, method: str, seed: int, run_dir: Path) -> dict:
    """The sweep's run function: train (or resume) run (method, seed), evaluate its policy per split, and probe
    what its actor's features hold of the seen objects (``object_probe.json``, :mod:`learning.diagnostics.object`)."""
    import torch

    from hybrid_transport.config.scenario import load_scenario
    from learning.dereco.stages import run_experiment
    from learning.diagnostics.object import probe_policy
    from learning.runs.checkpoints import compact_finished_run
    from learning.runs.experiment import TRAIN_TORCH_THREADS, load_experiment
    from learning.runs.policy_evaluation import evaluate_policy

    torch.set_num_threads(TRAIN_TORCH_THREADS)
    experiment = load_experiment(experiment_file, list(overrides))
    outcome = run_experiment(experiment, method, seed, Path(run_dir).parent)
    if outcome.run_dir != Path(run_dir):
        raise RuntimeError(f"run folder {outcome.run_dir} is not the sweep's {run_dir}")
    compact_finished_run(run_dir)  # what the repository keeps of a finished run
    results = {split: evaluate_policy(outcome.policy, load_scenario(path), trials=trials)
               for split, path in evaluations}
    seen = dict(evaluations).get("seen")
    if seen is not None:  # what the actor's features hold of the seen objects, for Table I's diagnostics
        probe_policy(outcome.policy, load_scenario(seen), run_dir, progress=False)
    return results


def evaluate_model_based(evaluations: tuple[tuple[str, str], ...], trials: int | None, name: str, seed: int,
                         run_dir: Path) -> dict:
    """The sweep's function for a model-based controller's cell: evaluate controller ``name`` (with each
    scenario's options for it) per split; ``seed`` is unused, the episodes fix the randomness."""
    import time

    from controllers.registry import controller_factory
    from hybrid_transport.config.scenario import load_scenario
    from hybrid_transport.evaluation.episodes import evaluate
    from hybrid_transport.provenance import provenance

    documents = {}
    for split, path in evaluations:
        scenario = load_scenario(path)
        make = controller_factory(name, scenario)
        started = time.perf_counter()
        result = evaluate(scenario, make, trials=trials, description=f"{name} ({split})")
        result.update(safety_filter=scenario.safety_filter.enabled, wall_s=time.perf_counter() - started,
                      provenance=provenance(scenario_file=scenario.source or None))
        documents[split] = {"scenario": scenario.name, "controllers": {name: result}}
    return documents


def parse_controllers(text: str) -> list[str]:
    """``--controllers``: comma-separated model-based controller names ('' for none); InputError naming a
    name that is not one (``policy`` and ``random`` are not model-based)."""
    names = [name.strip() for name in text.split(",") if name.strip()]
    for name in names:
        if name not in MODEL_BASED:
            raise InputError(f"option '--controllers' names {name!r}: allowed {', '.join(MODEL_BASED)} "
                             "(comma-separated, '' for none)")
    if len(set(names)) != len(names):
        raise InputError(f"option '--controllers' repeats a controller: {text!r}")
    return names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", metavar="EXPERIMENT",
                        help="experiment TOML file (its methods and seeds make the grid)")
    add_out_option(parser, "sweep folder (default: runs/EXPERIMENT_NAME)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides",
                        help="override an experiment setting for every run (repeatable)")
    parser.add_argument("--seen", default=str(scenarios_dir() / "eval_seen.toml"), help="seen-object evaluation")
    parser.add_argument("--unseen", default=str(scenarios_dir() / "eval_unseen.toml"), help="unseen-object evaluation")
    add_trials_option(parser, "evaluation episodes per object (default: the scenarios' evaluation.trials)")
    parser.add_argument("--controllers", default=",".join(MODEL_BASED),
                        help="model-based controllers evaluated on the same episodes, comma-separated "
                             "(default: %(default)s; '' for none)")
    ray = parser.add_mutually_exclusive_group()  # --num-cpus sizes the embedded Ray, which --address replaces
    ray.add_argument("--address", help="Ray cluster address (default: start Ray on this machine)")
    ray.add_argument("--num-cpus", type=int_in(1, MAX_RAY_CPUS),
                        help="CPUs of the embedded Ray (default: this machine's)")
    parser.add_argument("--cpus-per-run", type=float_in(0.0, MAX_RAY_CPUS, lo_open=True),
                        help="CPUs a run takes (default: the scenario's sim.threads)")
    parser.add_argument("--reference", help="method the others are compared with (default: the first)")
    parser.add_argument("--aggregate-only", action="store_true", help="no training: aggregate the finished runs")
    add_json_option(parser, 'print {"runs": [cell summaries], "aggregate": [files]} as one JSON object')
    add_no_progress_option(parser)


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.config.scenario import load_scenario
    from learning.dereco.methods import get_method
    from learning.dereco.stages import initial_teacher
    from learning.experiments.sweep import (
        check_cluster_address,
        model_based_runs,
        run_sweep,
        sweep_runs,
        write_aggregate,
    )
    from learning.runs.experiment import load_experiment

    controllers = parse_controllers(args.controllers)
    experiment = load_experiment(args.experiment, args.overrides)
    scenario = experiment.load_scenario()
    if args.reference is not None and args.reference not in experiment.methods:
        raise InputError(f"option '--reference' = {args.reference!r} is not a method of the experiment: "
                         f"allowed {', '.join(experiment.methods)}")
    evaluations = (("seen", args.seen), ("unseen", args.unseen))
    for split, path in evaluations:
        evaluation = load_scenario(path)  # a bad evaluation scenario stops the sweep before any training
        if evaluation.objects.one_hot_shapes != scenario.objects.one_hot_shapes:
            raise InputError(
                f"option '--{split}' = {path}: its objects.one_hot_shapes {list(evaluation.objects.one_hot_shapes)} "
                f"differ from the training scenario's {list(scenario.objects.one_hot_shapes)} ({experiment.scenario}); "
                f"give a {split}-object evaluation scenario whose one-hot ranges over the training shapes")
    cpus = args.cpus_per_run if args.cpus_per_run is not None else float(scenario.sim.threads)
    embedded = args.num_cpus or os.cpu_count() or 1  # run_sweep's default
    if args.address is None and cpus > embedded:
        raise InputError(f"option '--cpus-per-run' = {cpus:g}: a run would not fit the embedded Ray's {embedded} "
                         f"CPUs (--num-cpus): allowed (0, {embedded}]")
    if any(get_method(method).staged for method in experiment.methods):
        initial_teacher(experiment)  # stage1.init_from is a usable teacher before any run starts
    if args.address is not None and not args.aggregate_only:
        check_cluster_address(args.address)  # a closed port in one line, before the sweep folder is touched
    root = check_output_dir(args.out if args.out is not None else str(Path("runs") / experiment.name),
                            "option '--out'")
    runs = sweep_runs(experiment.methods, experiment.seeds, root)
    controller_runs = model_based_runs(controllers, root)
    if args.aggregate_only:
        controller_summaries = [_recorded(run) for run in controller_runs]
        summaries = [_recorded(run) for run in runs]
    else:
        resolved = tuple((s, str(Path(p).resolve())) for s, p in evaluations)
        ray_options = dict(address=args.address, num_cpus=args.num_cpus, cpus_per_run=cpus,
                           progress=not args.no_progress)
        controller_summaries = run_sweep(controller_runs, functools.partial(evaluate_model_based, resolved,
                                                                            args.trials), **ray_options)
        run_fn = functools.partial(train_and_evaluate, str(Path(args.experiment).resolve()), tuple(args.overrides),
                                   resolved, args.trials)
        summaries = run_sweep(runs, run_fn, **ray_options)
    summaries = [s | {"kind": "model_based"} for s in controller_summaries] + summaries
    aggregate = []
    if any("result" in s and s.get("kind") != "model_based" for s in summaries):
        aggregate = write_aggregate(summaries, root / "aggregate", args.reference)
    if args.json:
        print(json.dumps({"runs": summaries, "aggregate": [str(path) for path in aggregate]}, default=str))
        return 0
    for summary in summaries:
        cell = "model-based" if summary.get("kind") == "model_based" else f"seed {summary['seed']}"
        print(f"{summary['method']} {cell}: {summary.get('status', 'unfinished')} ({summary['run_dir']})")
    for path in aggregate:
        print(path)
    return 0


def _recorded(run) -> dict:
    """A cell's summary from its result file, without running anything (``--aggregate-only``); an unfinished
    cell's status says how far it got (:func:`learning.experiments.sweep.run_progress`)."""
    from learning.experiments.sweep import execute_run, run_progress

    if run.finished:
        return execute_run(_refuse, run)
    return {"method": run.method, "seed": run.seed, "run_dir": str(run.run_dir), "status": run_progress(run)}


def _refuse(method: str, seed: int, run_dir: Path) -> dict:
    raise RuntimeError(f"--aggregate-only never trains, but run {run_dir} is unfinished")
