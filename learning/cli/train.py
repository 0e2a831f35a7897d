"""Train a MARL method (DeReCo or a baseline) from an experiment file; resumable.

``hybrid-transport train EXPERIMENT [--method M] [--seed K] [--out DIR] [--set section.key=value ...]`` trains
(or resumes) one run of an experiment file (:mod:`learning.runs.experiment`) in a run folder (default
``runs/<experiment>/<method>_seed<K>``; layout in :mod:`learning.runs.checkpoints`, stages in
:mod:`learning.dereco.stages`). Rerunning the same command after a kill continues from the last checkpoint; for
DeReCo, from the last finished stage. A bad experiment file or override is refused before anything runs, naming
the key.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from hybrid_transport.cli.options import add_json_option, add_no_progress_option, add_out_option
from hybrid_transport.config.schema import InputError
from hybrid_transport.machine_limits import ENVS_PER_CPU, cpu_count, max_envs
from hybrid_transport.output_dir import check_output_dir
from learning.dereco.methods import METHODS

EXAMPLE = "hybrid-transport train scenarios/experiments/smoke.toml --no-progress"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("experiment", metavar="EXPERIMENT",
                        help="experiment TOML file, e.g. scenarios/experiments/dereco.toml")
    parser.add_argument("--method", choices=list(METHODS),
                        help="method to train (default: the experiment's, if it lists one)")
    parser.add_argument("--seed", type=int, help="run seed (default: the experiment's, if it lists one)")
    add_out_option(parser, "run folder, resumed if it holds a run (default: runs/EXPERIMENT/METHOD_seedSEED)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", dest="overrides",
                        help="override an experiment setting, e.g. --set mappo.actor_lr=3e-4 (repeatable)")
    add_json_option(parser, 'print {"policy": ..., "run_dir": ...} as one JSON object')
    add_no_progress_option(parser)


def _only(values: tuple, given: Any, option: str) -> Any:
    if given is not None:
        return given
    if len(values) != 1:
        raise InputError(f"option '{option}': the experiment lists {list(values)}, choose one")
    return values[0]


def run(args: argparse.Namespace) -> int:
    import torch

    from learning.dereco.stages import train
    from learning.runs.experiment import TRAIN_TORCH_THREADS, load_experiment
    from learning.runs.seeds import MAX_RUN_SEED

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
    default = f"runs/{experiment.name}/{method}_seed{seed}"
    out = check_output_dir(args.out if args.out is not None else default, "option '--out'")
    try:
        policy = train(scenario, experiment, out, method=method, seed=seed, progress=not args.no_progress)
    except InputError:
        raise  # a bad input found before the run folder is touched: one line, exit status 2
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    if args.json:
        print(json.dumps({"policy": str(policy), "run_dir": str(out)}))
    else:
        print(f"trained policy: {policy}")
    return 0
