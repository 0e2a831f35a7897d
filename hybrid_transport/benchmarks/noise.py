"""Noise tolerance of the cooperative grasp: the object-aware ``oracle`` with Gaussian noise on its executed commands.

The oracle (the scripted plan told each object's grasp points, :mod:`controllers.oracle`) is the controller that
solves every object noise-free, so what the noise costs is the grasp's tolerance, not a wrong grasp point.
For each configuration, it runs ``--trials`` episodes per object of the scenario (through
:func:`hybrid_transport.evaluation.episodes.run_episodes`, as ``run`` does); every control step
its actions (in [-1, 1]) get independent noise N(0, sigma^2) on the named action dimensions before they are
clipped and executed (the controller sees the noisy previous action in its next observation, as a policy does).
Reported: success and the failure types per configuration. This is the exploration noise a Gaussian policy
adds during training, so it says how much noise the task tolerates before grasps are shaken loose (see
``ModelSection.init_log_std`` in :mod:`learning.runs.experiment`).
"""

from __future__ import annotations

import argparse

import numpy as np

from hybrid_transport.cli.options import float_in, int_in
from hybrid_transport.machine_limits import MAX_TRIALS
from hybrid_transport.paths import scenarios_dir

NAME = "noise"

#: action dimensions of each configuration ([vx, vy, arm_lift, arm_flex, wrist_flex, gripper])
DIMENSIONS = {"none": [], "base": [0, 1], "arm_lift": [2], "arm_flex": [3], "wrist_flex": [4], "gripper": [5]}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=str(scenarios_dir() / "train.toml"))
    parser.add_argument("--trials", type=int_in(1, MAX_TRIALS), default=12,
                        help="episodes per object and configuration")
    parser.add_argument("--sigma", type=float_in(0.0, 10.0), default=0.3,
                        help="noise std on the dimensions of one configuration")
    parser.add_argument("--sigma-all", type=float_in(0.0, 10.0), default=0.1,
                        help="noise std of the all-dimensions configuration")
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=3)


class NoisyController:
    """Another controller's commands plus Gaussian noise N(0, diag(sigma^2)), clipped to [-1, 1]; what the
    evaluation loop tells the wrapped controller (its objects, the applied previous command) reaches it."""

    def __init__(self, controller, sigma: np.ndarray, seed: int) -> None:
        self.controller = controller
        self.sigma = np.asarray(sigma, dtype=float)
        self.rng = np.random.default_rng(seed)
        self.uses_object_knowledge = getattr(controller, "uses_object_knowledge", False)
        self.uses_previous_command = getattr(controller, "uses_previous_command", False)

    def inform(self, knowledge, mask: np.ndarray | None = None) -> None:
        self.controller.inform(knowledge, mask)

    def set_previous_command(self, command: np.ndarray) -> None:
        self.controller.set_previous_command(command)

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        self.controller.reset(num_envs, mask)

    def act(self, obs: np.ndarray) -> np.ndarray:
        action = np.asarray(self.controller.act(obs))
        return np.clip(action + self.rng.normal(0.0, 1.0, action.shape) * self.sigma, -1.0, 1.0)


def run(args: argparse.Namespace) -> dict:
    from controllers.oracle import OracleController
    from hybrid_transport.config.scenario import load_scenario
    from hybrid_transport.evaluation.episodes import run_episodes
    from hybrid_transport.task.rewards import OUTCOMES

    if args.trials < 1 or args.sigma < 0 or args.sigma_all < 0:
        raise ValueError("--trials must be positive and the noise levels non-negative")
    scenario = load_scenario(args.scenario)
    objects = tuple(dict.fromkeys(scenario.objects.names))
    result: dict = {"benchmark": NAME, "scenario": scenario.name, "objects": list(objects), "trials": args.trials,
                    "sigma": args.sigma, "sigma_all": args.sigma_all}
    configurations = {name: (dims, args.sigma) for name, dims in DIMENSIONS.items()}
    configurations["all"] = (list(range(6)), args.sigma_all)
    for name, (dims, level) in configurations.items():
        sigma = np.zeros(6)
        sigma[dims] = level
        outcomes = []
        for i, object_name in enumerate(objects):
            make = lambda: NoisyController(OracleController(scenario.sim.control_period), sigma, args.seed + i)  # noqa: B023,E731
            records, _ = run_episodes(scenario, make, object_name, args.trials, args.seed)
            outcomes += [r.outcome for r in records]
        for outcome in OUTCOMES:
            key = "success" if outcome == "success" else f"fail_{outcome}"
            result[f"{name}_{key}"] = outcomes.count(outcome) / len(outcomes)
    return result
