"""Train the transport task with skrl's MAPPO through the PettingZoo adapter: the example of using the ecosystem.

This is not the project's own training pipeline (``hybrid-transport train``, :mod:`learning.dereco.stages`): it shows
that :func:`hybrid_transport.task.marl_api.parallel_env` plugs into a MARL library as it is. skrl (the optional
``skrl`` extra: ``pip install -e ".[skrl]"``) wraps the PettingZoo environment, gives each robot a Gaussian
policy on its local observation and a value function on ``state()`` (the centralized critic input), and trains
them with MAPPO; TensorBoard logs and checkpoints go to ``OUT/mappo``.

    python -m learning.skrl_mappo scenarios/train.toml --timesteps 2400 --out results/skrl_mappo

One environment steps at a time here (PettingZoo's parallel API has one), so this is a demonstration of the
interface, not a fast trainer: the batched pipeline of ``hybrid-transport train`` is the one to use for results.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from hybrid_transport.config.scenario import Scenario, load_scenario
from hybrid_transport.config.schema import InputError
from hybrid_transport.task.marl_api import parallel_env

EXPERIMENT = "mappo"


@dataclass(frozen=True)
class SkrlMappoConfig:
    """The run: ``timesteps`` environment steps, one MAPPO update every ``rollouts`` of them."""

    timesteps: int = 2400
    rollouts: int = 240  # one 12 s episode per update
    learning_epochs: int = 4
    mini_batches: int = 4
    learning_rate: float = 5e-4
    hidden: tuple[int, ...] = (128, 128)
    entropy_loss_scale: float = 0.01
    seed: int = 0
    #: torch threads; the networks are small, and more threads only contend with MuJoCo's (the scenario's sim.threads)
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.timesteps < self.rollouts or self.rollouts < self.mini_batches or self.mini_batches < 1:
            raise ValueError(
                f"need timesteps >= rollouts >= mini_batches >= 1, got {self.timesteps}, {self.rollouts}, "
                f"{self.mini_batches}"
            )


def train(scenario: Scenario, config: SkrlMappoConfig, out: str | Path) -> Path:
    """Train both robots with skrl's MAPPO; returns the experiment folder: TensorBoard events, and in
    ``checkpoints/`` skrl's checkpoint after every update (``agent_STEP.pt``) and its best one."""
    import torch
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.memories.torch import RandomMemory
    from skrl.multi_agents.torch.mappo import MAPPO, MAPPO_CFG
    from skrl.resources.preprocessors.torch import RunningStandardScaler
    from skrl.trainers.torch import SequentialTrainer
    from skrl.utils import set_seed
    from skrl.utils.model_instantiators.torch import deterministic_model, gaussian_model

    torch.set_num_threads(config.torch_threads)
    set_seed(config.seed)
    env = wrap_env(parallel_env(scenario), wrapper="pettingzoo", verbose=False)
    layers = list(config.hidden)
    models = {}
    for agent in env.possible_agents:
        models[agent] = {
            "policy": gaussian_model(
                observation_space=env.observation_space(agent), action_space=env.action_space(agent),
                device=env.device, clip_actions=True, initial_log_std=-1.6,  # sigma 0.2, as learning/dereco/stages.py
                network=[{"name": "net", "input": "OBSERVATIONS", "layers": layers, "activations": "relu"}],
                output="ACTIONS",
            ),
            "value": deterministic_model(
                state_space=env.state_space(agent), action_space=env.action_space(agent), device=env.device,
                network=[{"name": "net", "input": "STATES", "layers": layers, "activations": "relu"}],
                output="ONE",
            ),
        }
    memories = {
        agent: RandomMemory(memory_size=config.rollouts, num_envs=env.num_envs, device=env.device)
        for agent in env.possible_agents
    }
    agents = env.possible_agents

    def per_agent(**kwargs: object) -> dict[str, dict]:
        # skrl reads a dict-valued setting as one entry per agent
        return {agent: dict(kwargs) for agent in agents}

    cfg = MAPPO_CFG(
        rollouts=config.rollouts,
        learning_epochs=config.learning_epochs,
        mini_batches=config.mini_batches,
        learning_rate=config.learning_rate,
        learning_rate_scheduler_kwargs=per_agent(),
        entropy_loss_scale=config.entropy_loss_scale,
        observation_preprocessor=RunningStandardScaler,
        observation_preprocessor_kwargs=per_agent(size=env.observation_space(agents[0]), device=env.device),
        state_preprocessor=RunningStandardScaler,
        state_preprocessor_kwargs=per_agent(size=env.state_space(agents[0]), device=env.device),
        value_preprocessor=RunningStandardScaler,
        value_preprocessor_kwargs=per_agent(size=1, device=env.device),
        time_limit_bootstrap=True,  # the task's episodes end by the time limit
    )
    cfg.experiment.directory = str(out)
    cfg.experiment.experiment_name = EXPERIMENT
    cfg.experiment.write_interval = config.rollouts
    cfg.experiment.checkpoint_interval = config.rollouts
    agent = MAPPO(
        possible_agents=env.possible_agents, models=models, memories=memories,
        observation_spaces=env.observation_spaces, state_spaces=env.state_spaces, action_spaces=env.action_spaces,
        device=env.device, cfg=cfg,
    )
    # skrl would close the environment at interpreter exit; close it here, when training ends
    trainer = SequentialTrainer(
        env=env, agents=agent, cfg={"timesteps": config.timesteps, "headless": True, "close_environment_at_exit": False}
    )
    try:
        trainer.train()
    finally:
        env.close()
    return Path(out) / EXPERIMENT


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m learning.skrl_mappo", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--timesteps", type=int, default=SkrlMappoConfig.timesteps, help="environment steps")
    parser.add_argument("--rollouts", type=int, default=SkrlMappoConfig.rollouts, help="steps per update")
    parser.add_argument("--seed", type=int, default=SkrlMappoConfig.seed)
    parser.add_argument("--out", default="results/skrl_mappo", help="output folder")
    args = parser.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        config = SkrlMappoConfig(
            timesteps=args.timesteps, rollouts=args.rollouts, seed=args.seed,
            mini_batches=min(SkrlMappoConfig.mini_batches, args.rollouts),
        )
    except (InputError, ValueError) as error:  # a bad input: one line and exit status 2, as the CLI's
        print("error: " + " ".join(str(error).split()), file=sys.stderr)
        return 2
    folder = train(scenario, config, args.out)
    print(f"wrote TensorBoard logs and checkpoints to {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
