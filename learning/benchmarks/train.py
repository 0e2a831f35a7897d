"""Training throughput: environment steps per second of MAPPO iterations, rollouts and updates included.

Times ``--iterations`` iterations (after one warm-up iteration) of the training defaults
(``learning.runs.experiment.TRAIN_MAPPO``, input normalization on, one torch thread), and beside them, in the
same run and on the same batch, the MAPPO reference settings (rollout 200, 15 epochs, 1 minibatch) and the
environment alone stepping smoothed random actions: the ceiling that training approaches as the update cost goes
to zero.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.methods import METHODS, build_networks, get_method
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.runs.experiment import TRAIN_MAPPO, TRAIN_TORCH_THREADS

#: the settings that differ from the reference and set the cost of an iteration
COST_SETTINGS = ("rollout_length", "ppo_epochs", "num_minibatches")

NAME = "train"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    parser.add_argument("--method", default="mappo_w_pi", choices=list(METHODS))
    parser.add_argument("--num-envs", type=int, default=None, help="parallel envs (default: the scenario's)")
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations per setting")
    parser.add_argument("--no-reference", action="store_true", help="skip the reference MAPPO settings")


def _iterations_per_s(env: TransportEnv, method: str, config: MAPPOConfig, iterations: int,
                      normalize_inputs: bool) -> dict[str, float]:
    torch.manual_seed(0)
    actor, critic, _ = build_networks(get_method(method), env, normalize_inputs=normalize_inputs)
    trainer = MAPPOTrainer(env, actor, critic, config)
    trainer.train_iteration()  # warm-up: first reset, allocator, lazy initialization
    rollout = update = 0.0
    begin = time.perf_counter()
    for _ in range(iterations):
        stats = trainer.train_iteration()
        rollout += stats["rollout_time_s"]
        update += stats["update_time_s"]
    elapsed = time.perf_counter() - begin
    steps = iterations * env.num_envs * config.rollout_length
    return {"env_steps_per_s": steps / elapsed, "rollout_env_steps_per_s": steps / rollout,
            "update_share": update / (rollout + update), "update_s_per_iteration": update / iterations}


def _env_only_steps_per_s(env: TransportEnv, steps: int) -> float:
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    action = np.zeros((env.num_envs, env.num_agents, env.act_dim))
    begin = time.perf_counter()
    for _ in range(steps):
        action = 0.9 * action + 0.1 * rng.uniform(-1.0, 1.0, action.shape)
        env.step(action)
    return env.num_envs * steps / (time.perf_counter() - begin)


def run(args: argparse.Namespace) -> dict:
    if args.iterations < 1:
        raise ValueError(f"--iterations must be >= 1, got {args.iterations}")
    torch.set_num_threads(TRAIN_TORCH_THREADS)
    scenario = load_scenario(args.scenario)
    env = TransportEnv(scenario, num_envs=args.num_envs)
    try:
        config = MAPPOConfig.from_settings(TRAIN_MAPPO, seed=0)
        ours = _iterations_per_s(env, args.method, config, args.iterations, normalize_inputs=True)
        result: dict = {
            "benchmark": NAME,
            "scenario": scenario.name,
            "method": args.method,
            "batch": env.num_envs,
            "torch_threads": TRAIN_TORCH_THREADS,
            "settings": {name: getattr(config, name) for name in COST_SETTINGS},
            **ours,
        }
        if not args.no_reference:
            defaults = MAPPOConfig()
            reference = _iterations_per_s(env, args.method, defaults, args.iterations, normalize_inputs=False)
            result["reference_settings"] = {name: getattr(defaults, name) for name in COST_SETTINGS}
            result.update({f"reference_{key}": value for key, value in reference.items()})
            result["speedup_over_reference"] = ours["env_steps_per_s"] / reference["env_steps_per_s"]
        result["reference_env_only_steps_per_s"] = _env_only_steps_per_s(env, 2 * config.rollout_length)
        result["fraction_of_env_only"] = ours["env_steps_per_s"] / result["reference_env_only_steps_per_s"]
    finally:
        env.close()
    return result

