"""Stage-2 read-outs against the trivial predictor, on one dataset collected with a stage-1 teacher.

Collects ``--trials`` episodes of the teacher (default: the shipped ``checkpoints/dereco_seed0/stage1.pt``) on
the train scenario as stage 2 does (learning/dereco/stage2.py), then fits each read-out (``embedding``: the LSTM
predicts g, the paper's; ``privileged``: it predicts p, passed through the frozen stage-1 layer) for ``--epochs``
epochs on the same split, and reports each one's validation error beside the trivial predictor's g(o, mean p),
over all steps and over the first ``early_steps`` (40) steps, with the ratios; the target is a ratio of at most 0.5.
"""

from __future__ import annotations

import argparse
import time

import torch

from hybrid_transport.cli.options import add_num_envs_option, add_trials_option, int_in
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import data_root, scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.methods import actor_from_spec
from learning.dereco.stage2 import collect_encoder_dataset, train_adaptive_encoder
from learning.runs.checkpoints import load_checkpoint
from learning.runs.experiment import STAGE2_READOUTS, TRAIN_TORCH_THREADS, Stage2Section
from learning.runs.seeds import STAGE2_SEED_OFFSET, seed_base

NAME = "encoder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", default=str(data_root() / "checkpoints" / "dereco_seed0" / "stage1.pt"))
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    add_num_envs_option(parser, default=32)
    add_trials_option(parser, "teacher episodes collected", default=256, hi=1_000_000)
    parser.add_argument("--epochs", type=int_in(1, 100_000), default=40)


def run(args: argparse.Namespace) -> dict:
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    state = load_checkpoint(args.checkpoint)
    teacher = actor_from_spec(state["actor_spec"])
    teacher.load_state_dict(state["actor"])
    start = time.perf_counter()
    with TransportEnv(load_scenario(args.scenario), num_envs=args.num_envs) as env:
        data = collect_encoder_dataset(env, teacher, args.trials, seed_base(0) + STAGE2_SEED_OFFSET)
    result: dict = {"benchmark": NAME, "checkpoint": args.checkpoint, "episodes": args.trials,
                    "epochs": args.epochs, "collect_s": time.perf_counter() - start}
    for readout in STAGE2_READOUTS:
        start = time.perf_counter()
        settings = Stage2Section(episodes=args.trials, epochs=args.epochs, readout=readout)
        _, report = train_adaptive_encoder(data, teacher.encoder, settings, seed=0)
        result[readout] = {**report, "fit_s": time.perf_counter() - start}
    return result
