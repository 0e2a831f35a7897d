"""The safety filter in environment episodes: infeasible QPs, fallback rungs, largest acceleration asked.

Runs ``--trials`` episodes of one object after another of the scenario (default
``eval_seen.toml``: bar, cylinder, board) with one controller, as ``evaluate`` does, and counts
per robot-step the filter's :class:`~hybrid_transport.kinematics.safety_filter.FilterStatus`
(``OK`` or a fallback rung; every non-``OK`` status is a QP that was infeasible as posed), and
the largest acceleration ``|u_t - u_{t-1}| / dt`` any applied command asked for, per command
component, against the filter's acceleration limit (the previous command of an episode's
first step is zero). ``previous_action_gap`` measures how far the policy's own previous action
(what it observes, the paper's ``a_{t-1}``) is from the command the environment applied: the
mean and largest ``|a_{t-1} * scale - u_{t-1}|`` and the share of steps where they differ by
more than the filter's tolerance (float32 rounding alone exceeds it) and than 1e-3.
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_transport.cli.options import add_trials_option, int_in
from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.evaluation.episodes import controller_commands, object_scenario, tell_object_knowledge
from hybrid_transport.kinematics.safety_filter import TOLERANCE, FilterStatus
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import NUM_AGENTS, VELOCITY_SCALE, TransportEnv

NAME = "filter"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "eval_seen.toml"))
    parser.add_argument("--controller", default="scripted", help="scripted, oracle, mpc, random or policy")
    parser.add_argument("--checkpoint", default=None, help="policy checkpoint (controller 'policy')")
    add_trials_option(parser, "episodes in all, split over the scenario's objects", default=32)
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=None,
                        help="default: the scenario's evaluation seed")


def run(args: argparse.Namespace) -> dict:
    from controllers.registry import controller_factory

    scenario = load_scenario(args.scenario)
    options = dict(scenario.controller.options)
    if args.checkpoint:
        options["checkpoint"] = args.checkpoint
    make = controller_factory(args.controller, scenario, options)
    objects = list(dict.fromkeys(scenario.objects.names))
    per_object = [args.trials // len(objects) + (k < args.trials % len(objects)) for k in range(len(objects))]
    seed = scenario.evaluation.seed if args.seed is None else args.seed
    status_counts = np.zeros(len(FilterStatus), dtype=np.int64)
    max_accel = np.zeros(5)
    gaps: list[np.ndarray] = []
    episodes = 0
    limit = None
    for index, (name, trials) in enumerate(zip(objects, per_object)):
        if trials == 0:
            continue
        env = TransportEnv(object_scenario(scenario, name, trials))
        limit = env.safety.max_acceleration
        controller = make()
        out = env.reset(seed=seed + index)
        controller.reset(trials)
        tell_object_knowledge(controller, env, None)  # the oracle's objects (episodes here never reset mid-run)
        previous = np.zeros((trials, NUM_AGENTS, 5))
        for _ in range(env.episode_steps):
            out = env.step(controller_commands(controller, out))
            status_counts += np.bincount(out.info["filter_status"].ravel(), minlength=len(FilterStatus))
            applied = out.info["applied_command"]
            max_accel = np.maximum(max_accel, np.abs(applied - previous).max(axis=(0, 1)) / env.control_period)
            observed = out.obs[..., :5].astype(float) * VELOCITY_SCALE  # a_{t-1} as the policy sees it
            gaps.append(np.abs(observed - applied).max(axis=-1).ravel())
            previous = out.info["previous_command"]
        episodes += trials
        env.close()
    assert limit is not None
    gap = np.concatenate(gaps)
    calls = int(status_counts.sum())
    fallbacks = {FilterStatus(s).name: int(status_counts[s]) for s in range(1, len(FilterStatus))}
    return {
        "benchmark": NAME,
        "scenario": scenario.name,
        "controller": args.controller,
        "episodes": episodes,
        "robot_steps": calls,
        "infeasible_qps": int(status_counts[FilterStatus.SOFTENED : FilterStatus.BRAKED + 1].sum()),
        "fallback_rungs": fallbacks,
        "max_acceleration": max_accel.tolist(),
        "acceleration_limit": limit.tolist(),
        "max_acceleration_over_limit": float(np.max(max_accel / limit)),
        "previous_action_gap": {
            "mean": float(gap.mean()),
            "max": float(gap.max()),
            "share_above_tolerance": float(np.mean(gap > TOLERANCE)),
            "share_above_1e-3": float(np.mean(gap > 1e-3)),
        },
    }
