"""PPO step-size rules on a trained policy: how far each iteration moves it (approximate KL, clip fraction).

Continues a policy checkpoint that holds its trainer state (default: the shipped DeReCo teacher,
``checkpoints/dereco_seed0/stage1.pt``: actor, critic and value normalizer) with MAPPO for ``--iterations``
iterations on the train scenario, once per rule, each from the same state and the same seed, with the training
defaults (``learning.runs.experiment.TRAIN_MAPPO``) but for the rule and with no log-std floor. Rules: ``constant``
(the reference's 5e-4), ``kl_adaptive`` (the learning rate follows the update's KL, learning/ppo/mappo.py),
``kl_stop`` (constant rate, epochs stopped once an epoch's minibatch KL exceeds 0.02), ``kl_adaptive+stop``
(both, the stop at 0.03). Per rule: the median and largest update KL (measured after the epochs on the whole
rollout), the share of iterations above 0.02, the median minibatch KL and clip fraction, the learning rates
and the epochs run.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch

from hybrid_transport.cli.options import int_in
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.machine_limits import max_envs
from hybrid_transport.paths import data_root, scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.methods import actor_from_spec
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.ppo.networks import build_critic
from learning.runs.checkpoints import load_checkpoint
from learning.runs.experiment import TRAIN_MAPPO, TRAIN_TORCH_THREADS

NAME = "step_size"
RULES = {
    "constant": dict(lr_schedule="constant"),
    "kl_adaptive": dict(lr_schedule="kl_adaptive"),
    "kl_stop": dict(lr_schedule="constant", kl_stop=0.02),
    "kl_adaptive+stop": dict(lr_schedule="kl_adaptive", kl_stop=0.03),
}
SEED = 1_000_060_000  # a training seed of run 0's stage 3: no evaluation scenario uses it


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", default=str(data_root() / "checkpoints" / "dereco_seed0" / "stage1.pt"))
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    parser.add_argument("--num-envs", type=int_in(1, max_envs()), default=32)
    parser.add_argument("--iterations", type=int_in(1, 100_000), default=10)
    parser.add_argument("--rules", default="constant,kl_adaptive,kl_stop,kl_adaptive+stop")


def run(args: argparse.Namespace) -> dict:
    rules = args.rules.split(",")
    unknown = [rule for rule in rules if rule not in RULES]
    if unknown or args.iterations < 1:
        raise ValueError(f"--rules must name {', '.join(RULES)} (got {unknown}); --iterations >= 1")
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    state = load_checkpoint(args.checkpoint)
    if "trainer" not in state:
        raise ValueError(f"{args.checkpoint} holds no trainer state (critic, value normalizer) to continue from")
    result: dict = {"benchmark": NAME, "checkpoint": args.checkpoint, "iterations": args.iterations}
    with TransportEnv(load_scenario(args.scenario), num_envs=args.num_envs) as env:
        for rule in rules:
            actor = actor_from_spec(state["actor_spec"])
            actor.load_state_dict(state["actor"])
            critic = build_critic(env.obs_dim, env.priv_dim,
                                  normalize_inputs=bool(state["actor_spec"].get("normalize_inputs", False)))
            settings = dataclasses.replace(TRAIN_MAPPO, min_log_std=-20.0, **RULES[rule])
            trainer = MAPPOTrainer(env, actor, critic, MAPPOConfig.from_settings(settings, seed=SEED))
            trainer.critic.load_state_dict(state["trainer"]["critic"])
            trainer.value_norm.load_state_dict(state["trainer"]["value_norm"])
            stats = [trainer.train_iteration() for _ in range(args.iterations)]
            column = {key: np.array([s[key] for s in stats]) for key in stats[0]}
            result[rule] = {
                "update_kl_median": float(np.median(column["update_kl"])),
                "update_kl_max": float(column["update_kl"].max()),
                "update_kl_above_0.02": float(np.mean(column["update_kl"] > 0.02)),
                "minibatch_kl_median": float(np.median(column["approx_kl"])),
                "clip_fraction_median": float(np.median(column["clip_fraction"])),
                "actor_lr": [float(v) for v in column["actor_lr"]],
                "epochs_run_mean": float(column["ppo_epochs_run"].mean()),
                "mean_reward": float(column["mean_reward"].mean()),
            }
    return result
