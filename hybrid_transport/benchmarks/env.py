"""Throughput of the full environment step against mujoco.rollout alone on the same batch."""

from __future__ import annotations

import argparse
import time

import numpy as np

from hybrid_transport.benchmarks.calibration import raw_rollout_steps_per_s
from hybrid_transport.cli.options import add_num_envs_option, int_in
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv

NAME = "env"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    add_num_envs_option(parser, "parallel environments (default: the scenario's sim.num_envs)")
    parser.add_argument("--steps", type=int_in(1, 1_000_000), default=100, help="control steps timed")
    parser.add_argument("--no-safety-filter", action="store_true")


def run(args: argparse.Namespace) -> dict:
    scenario = load_scenario(args.scenario)
    env = TransportEnv(scenario, num_envs=args.num_envs, safety_filter=False if args.no_safety_filter else None)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    action = np.zeros((env.num_envs, 2, 6))
    actions = []
    for _ in range(args.steps + 10):
        action = 0.9 * action + 0.1 * rng.uniform(-1, 1, action.shape)  # smooth random exploration
        actions.append(action.copy())
    for a in actions[:10]:
        env.step(a)
    # Time spent inside the safety filter's batched call, as a share of the environment step.
    filter_seconds = [0.0]
    batched = env.safety.filter_batch

    def timed_filter(*call_args, **call_kwargs):
        t0 = time.perf_counter()
        result = batched(*call_args, **call_kwargs)
        filter_seconds[0] += time.perf_counter() - t0
        return result

    env.safety.filter_batch = timed_filter
    begin = time.perf_counter()
    interventions = 0
    for a in actions[10:]:
        out = env.step(a)
        interventions += int(out.info["interventions"].sum())
    elapsed = time.perf_counter() - begin
    env.safety.filter_batch = batched
    env_rate = env.num_envs * args.steps / elapsed
    raw_rate = raw_rollout_steps_per_s(env, args.steps)
    result = {
        "benchmark": NAME,
        "scenario": scenario.name,
        "batch": env.num_envs,
        "substeps": env.substeps,
        "threads": scenario.sim.threads,
        "timestep_s": scenario.sim.timestep,
        "safety_filter": env.safety_filter_enabled,
        "env_steps_per_s": env_rate,
        "raw_env_steps_per_s": raw_rate,
        "ratio": env_rate / raw_rate,
        "physics_steps_per_s": env_rate * env.substeps,
        "safety_filter_interventions_per_robot_step": interventions / (args.steps * env.num_envs * 2),
        "safety_filter_share_of_step": filter_seconds[0] / elapsed,
        "safety_filter_us_per_robot": filter_seconds[0] / (args.steps * env.num_envs * 2) * 1e6,
        "target_safety_filter_share": 0.15,
        "target_ratio": 0.8,
    }
    env.close()
    return result
