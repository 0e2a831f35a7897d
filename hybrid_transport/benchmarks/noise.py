"""Noise tolerance of the cooperative grasp: the scripted controller with Gaussian noise on its executed commands.

For each configuration, the scripted controller runs ``--episodes`` episodes of the scenario; every control step
its actions (in [-1, 1]) get independent noise N(0, sigma^2) on the named action dimensions before they are
clipped and executed (the controller sees the noisy previous action in its next observation, as a policy does).
Reported: success and the failure types per configuration. This is the exploration noise a Gaussian policy
adds during training, so it says how much noise the task tolerates before grasps are shaken loose (see
``INIT_LOG_STD`` in :mod:`learning.stages`).
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_transport.paths import scenarios_dir

NAME = "noise"

#: action dimensions of each configuration ([vx, vy, arm_lift, arm_flex, wrist_flex, gripper])
DIMENSIONS = {"none": [], "base": [0, 1], "arm_lift": [2], "arm_flex": [3], "wrist_flex": [4], "gripper": [5]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    parser.add_argument("--episodes", type=int, default=32, help="episodes per configuration")
    parser.add_argument("--sigma", type=float, default=0.3, help="noise std on the dimensions of one configuration")
    parser.add_argument("--sigma-all", type=float, default=0.1, help="noise std of the all-dimensions configuration")
    parser.add_argument("--seed", type=int, default=3)


def noisy_episodes(scenario, sigma: np.ndarray, episodes: int, seed: int) -> dict[str, float]:
    """Outcome fractions of ``episodes`` scripted episodes with noise std ``sigma`` (6,) on the executed actions."""
    from controllers.scripted import ScriptedController
    from hybrid_transport.env import TransportEnv
    from hybrid_transport.rewards import OUTCOMES

    rng = np.random.default_rng(seed)
    counts = np.zeros(len(OUTCOMES), dtype=np.int64)
    n = min(episodes, scenario.sim.num_envs)
    controller = ScriptedController(scenario.sim.control_period)
    with TransportEnv(scenario, num_envs=n) as env:
        out = env.reset(seed=seed)
        controller.reset(n)
        counted = np.ones(n, dtype=bool)
        started = n
        while counts.sum() < episodes:
            action = controller.act(out.obs) + rng.normal(0.0, 1.0, (n, 2, 6)) * sigma
            out = env.step(np.clip(action, -1.0, 1.0))
            for k in np.flatnonzero(out.done):
                if counted[k]:
                    counts[out.info["outcome"][k]] += 1
                counted[k] = started < episodes
                started += 1
            if out.done.any():
                controller.reset(n, out.done)
    fractions = counts / episodes
    return {("success" if name == "success" else f"fail_{name}"): float(f) for name, f in zip(OUTCOMES, fractions)}


def run(args: argparse.Namespace) -> dict:
    from hybrid_transport.scenario import load_scenario

    if args.episodes < 1 or args.sigma < 0 or args.sigma_all < 0:
        raise ValueError("--episodes must be positive and the noise levels non-negative")
    scenario = load_scenario(args.scenario)
    result: dict = {"benchmark": NAME, "scenario": scenario.name, "episodes": args.episodes, "sigma": args.sigma,
                    "sigma_all": args.sigma_all}
    configurations = {name: (dims, args.sigma) for name, dims in DIMENSIONS.items()}
    configurations["all"] = (list(range(6)), args.sigma_all)
    for name, (dims, level) in configurations.items():
        sigma = np.zeros(6)
        sigma[dims] = level
        for key, value in noisy_episodes(scenario, sigma, args.episodes, args.seed).items():
            result[f"{name}_{key}"] = value
    return result
