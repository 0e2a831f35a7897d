"""A DeReCo run's encoder against the trivial predictor on its student's own rollouts.

``hybrid-transport probe-encoder --checkpoint RUN`` measures a finished DeReCo run's stage-2 encoder on its
student's own rollouts. The stage-2 fit reports the encoder's validation error on the data it was fitted to; when
that data holds only the teacher's rollouts, the encoder can read p back from the teacher's own actions and states
and still tell its student nothing (:func:`~learning.dereco.stage2.student_rollout_losses`). Runs trained since
the pipeline judges the encoder on the student's rollouts report it in ``stage2_report.json``; this command
measures it for any run folder holding ``stage1.pt`` and ``stage2.pt`` (the shipped ablations included): fresh
rollouts of the stage-1 actor with the stage-2 encoder on the run's training scenario, labelled with the
teacher's g_t, and the encoder's and the trivial predictor's errors (p_mean: the prior E[p] of the scenario,
:func:`~learning.dereco.delayed_privilege.prior_privileged_information`). It writes ``encoder_probe.json`` into
``--out`` and prints the report.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hybrid_transport.cli.options import (
    add_checkpoint_option,
    add_json_option,
    add_out_option,
    add_refused_positional,
    add_trials_option,
    int_in,
    output_dir_or_fresh,
)
from hybrid_transport.config.schema import InputError

PROBE_FILE = "encoder_probe.json"
EXAMPLE = "hybrid-transport probe-encoder --checkpoint checkpoints/table1/dereco_seed0 --trials 16"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_checkpoint_option(parser, "DeReCo run folder with stage2.pt and experiment.toml (and stage1.pt)",
                          required=True, metavar="RUN")
    add_refused_positional(parser, "--checkpoint RUN")
    parser.add_argument("--stage1", help="the teacher's stage1.pt (default: the one in the run folder)")
    add_trials_option(parser, "student episodes", default=128)
    parser.add_argument("--early-steps", type=int_in(1, 100_000), default=40, help="first steps reported apart")
    add_out_option(parser, f"folder for {PROBE_FILE} (default: a fresh runs/probe-encoder-RUN)")
    add_json_option(parser, "print the report as one JSON object (default: indented)")


def run(args: argparse.Namespace) -> int:
    import torch

    from hybrid_transport.output_dir import prepare_output_dir
    from hybrid_transport.task.env import TransportEnv
    from learning.dereco.delayed_privilege import prior_privileged_information
    from learning.dereco.methods import actor_from_spec
    from learning.dereco.stage2 import student_rollout_losses
    from learning.dereco.stage3 import stage3_actor
    from learning.dereco.stages import encoder_from_state
    from learning.runs.checkpoints import load_checkpoint
    from learning.runs.experiment import TRAIN_TORCH_THREADS, load_experiment
    from learning.runs.seeds import ENCODER_PROBE_SEED_OFFSET, seed_base

    run_dir = Path(args.checkpoint)
    missing = [name for name in ("stage2.pt", "experiment.toml") if not (run_dir / name).is_file()]
    if missing:
        raise InputError(f"option '--checkpoint' = {args.checkpoint!r}: no {', '.join(missing)} in it (a DeReCo "
                         "run folder)")
    teacher_file = Path(args.stage1) if args.stage1 else run_dir / "stage1.pt"
    if not teacher_file.is_file():
        raise InputError(f"no teacher checkpoint {teacher_file}: give one with '--stage1'")
    out = prepare_output_dir(output_dir_or_fresh(args.out, "probe-encoder", run_dir.resolve().name),
                             "option '--out'")
    print(f"writing results to {out}", file=sys.stderr)
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    stage1, stage2 = load_checkpoint(teacher_file), load_checkpoint(run_dir / "stage2.pt")
    teacher = actor_from_spec(stage1["actor_spec"])
    teacher.load_state_dict(stage1["actor"])
    encoder = encoder_from_state(stage2)
    scenario = load_experiment(run_dir / "experiment.toml").load_scenario()
    env = TransportEnv(scenario)
    try:
        prior = torch.as_tensor(prior_privileged_information(env))[None]
        _, priv_mean = teacher.normalize(torch.zeros(1, teacher.obs_dim), prior)
        report = student_rollout_losses(env, teacher, stage3_actor(teacher, encoder), encoder, priv_mean[0],
                                        episodes=args.trials, early_steps=args.early_steps,
                                        seed=seed_base(int(stage1["seed"])) + ENCODER_PROBE_SEED_OFFSET)
    finally:
        env.close()
    report["fit_on_its_own_data"] = {key: stage2["losses"][key] for key in
                                     ("validation_loss", "trivial_loss", "loss_ratio_to_trivial",
                                      "early_loss_ratio_to_trivial")}
    (out / PROBE_FILE).write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report) if args.json else json.dumps(report, indent=2))
    return 0
