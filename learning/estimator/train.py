"""Train the description estimator DAgger-style on the ``estimated`` controller's own rollouts.

The estimator's inputs depend on how the robot moves (where it probes, when it regrasps), and the controller moves
as its estimate says; a regressor fitted on another controller's rollouts (the oracle's, a DeReCo student's) meets
histories at run time that it never saw. So the data come from the controller itself (Ross et al.'s DAgger, with
the truth as the expert's label)::

    prior  = mean true description over the training episodes (the estimate before contact)
    D_0    = rollouts of `estimated` with the constant prior (it never regrasps: its plan is the prior's)
    for j = 1 .. iterations:
        fit the LSTM on D_0 u ... u D_{j-1} (warm start), loss: sum_t ||(d_t - d*) / sigma_d||^2
        D_j = rollouts of `estimated` with the fitted estimator, every step labelled with the truth d*
    validate: rollouts with the final estimator on held-out seeds; RMSE against the truth, and the prior's

Rollouts run on the training scenarios only: ``scenarios/train.toml`` (the paper's three seen shapes) and
``scenarios/train_procedural.toml`` (the procedural family, which excludes every evaluation object), each also as a
copy with the deployment's sensing and command chain (``checkpoints/estimated/train_deployed.toml``,
``train_procedural_deployed.toml``: ``real_robot.toml``'s sensor models, link, zones and servo variation, none of
its objects), equally many episodes of each, never an evaluation object. Without the deployment copies the
estimator reads the deployment's 60 Hz, noisy, delayed force signal of a held board as closing on air and moves the
grasp inward. Every step of an episode is labelled with its episode's
:func:`controllers.oracle.describe` (the truth is the same all episode); an environment that ends early (a diverged
simulation, which resets it) contributes its steps up to the end only.

Run::

    .venv/bin/python -m learning.estimator.train --out checkpoints/estimated

writes ``estimator.pt`` (:func:`learning.estimator.model.save_estimator`), ``training_log.csv`` (per iteration and
epoch: the training loss; per iteration: the rollouts' success, over all and per scenario) and
``training_report.json`` (the validation errors and success).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from controllers.estimated import EstimatedController
from controllers.oracle import DESCRIPTION_DIM, DESCRIPTION_NAMES, describe
from hybrid_transport.config.scenario import Scenario, load_scenario
from hybrid_transport.evaluation.episodes import controller_commands
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import NUM_AGENTS, TransportEnv
from hybrid_transport.task.rewards import OUTCOMES
from learning.estimator.controller import DEFAULT_CHECKPOINT
from learning.estimator.model import DescriptionLSTM, LearnedEstimator, save_estimator

#: the folder of the shipped estimator, which holds the deployment-sensing copies of the training scenarios
ESTIMATED_DIR = DEFAULT_CHECKPOINT.parent
#: the training scenarios' files: the paper's seen shapes and the family, each also with the deployment's sensing
TRAINING_SCENARIOS = (scenarios_dir() / "train.toml", scenarios_dir() / "train_procedural.toml",
                      ESTIMATED_DIR / "train_deployed.toml", ESTIMATED_DIR / "train_procedural_deployed.toml")


@dataclass
class Rollouts:
    """Robot-episodes: observations (B, T, 27), which steps belong to the episode (B, T), true descriptions (B, D),
    the episodes' outcomes and the scenarios they come from (B / 2 each: one per environment)."""

    obs: np.ndarray
    mask: np.ndarray
    labels: np.ndarray
    outcomes: list[str]
    sources: list[str]

    @staticmethod
    def join(parts: list[Rollouts]) -> Rollouts:
        return Rollouts(np.concatenate([p.obs for p in parts]), np.concatenate([p.mask for p in parts]),
                        np.concatenate([p.labels for p in parts]), [o for p in parts for o in p.outcomes],
                        [s for p in parts for s in p.sources])

    def success(self) -> dict[str, float]:
        """The episodes' success rate, over all and per source scenario."""
        rates = {"all": self.outcomes.count("success") / len(self.outcomes)}
        for source in dict.fromkeys(self.sources):
            mine = [o for o, s in zip(self.outcomes, self.sources) if s == source]
            rates[source] = mine.count("success") / len(mine)
        return rates


class ConstantEstimator:
    """A :class:`controllers.estimated.DescriptionEstimator` that always answers ``estimate`` (the prior)."""

    def __init__(self, estimate: np.ndarray) -> None:
        self.estimate = np.asarray(estimate, dtype=float)
        self._num_envs = 0

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        self._num_envs = num_envs

    def prior(self, num_envs: int) -> np.ndarray:
        return np.broadcast_to(self.estimate, (num_envs, NUM_AGENTS, DESCRIPTION_DIM)).copy()

    def update(self, obs: np.ndarray) -> np.ndarray:
        return self.prior(self._num_envs)


def training_scenario(path: Path, num_envs: int) -> Scenario:
    """A training scenario with ``num_envs`` environments and one simulation thread (the machine is shared)."""
    scenario = load_scenario(path)
    return scenario.replace(sim=dataclasses.replace(scenario.sim, num_envs=num_envs, threads=1))


def true_descriptions(env: TransportEnv) -> np.ndarray:
    """The current episodes' true descriptions (N, 2, D)."""
    return np.array([[describe(k, a).as_vector() for a in range(NUM_AGENTS)] for k in env.object_knowledge()])


def collect(scenario: Scenario, estimator, seed: int) -> Rollouts:
    """One batch of episodes of ``scenario`` (its ``num_envs``) run by ``estimated`` on ``estimator``, labelled."""
    env = TransportEnv(scenario)
    try:
        controller = EstimatedController(scenario.sim.control_period, estimator)
        out = env.reset(seed=seed)
        controller.reset(env.num_envs)
        labels = true_descriptions(env)
        steps = env.episode_steps
        obs = np.zeros((env.num_envs, NUM_AGENTS, steps, out.obs.shape[-1]), dtype=np.float32)
        mask = np.zeros((env.num_envs, steps), dtype=bool)
        running = np.ones(env.num_envs, dtype=bool)
        outcomes = [""] * env.num_envs
        for t in range(steps):
            obs[running, :, t] = out.obs[running]
            mask[running, t] = True
            out = env.step(controller_commands(controller, out))
            for k in np.flatnonzero(out.done & running):
                outcomes[k] = OUTCOMES[int(out.info["outcome"][k])]
            running &= ~out.done
            if not running.any():
                break
    finally:
        env.close()
    return Rollouts(obs.reshape(-1, steps, obs.shape[-1]), np.repeat(mask, NUM_AGENTS, axis=0),
                    labels.reshape(-1, DESCRIPTION_DIM).astype(np.float32), outcomes, [scenario.name] * env.num_envs)


def collect_all(num_envs: int, estimator, seed: int) -> Rollouts:
    """:func:`collect` on every training scenario, the k-th with seed ``seed + k``."""
    return Rollouts.join([collect(training_scenario(path, num_envs), estimator, seed + k)
                          for k, path in enumerate(TRAINING_SCENARIOS)])


def prior_description(num_envs: int, seed: int) -> np.ndarray:
    """The training prior: the mean true description over a batch of each training scenario's episodes."""
    rows = []
    for k, path in enumerate(TRAINING_SCENARIOS):
        env = TransportEnv(training_scenario(path, num_envs))
        try:
            env.reset(seed=seed + k)
            rows.append(true_descriptions(env).reshape(-1, DESCRIPTION_DIM))
        finally:
            env.close()
    return np.concatenate(rows).mean(axis=0)


def fit(model: DescriptionLSTM, data: Rollouts, epochs: int, batch: int, lr: float, seed: int) -> list[float]:
    """Minimize the masked standardized squared error over ``epochs`` passes; the mean loss of each epoch."""
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    obs, mask = torch.from_numpy(data.obs), torch.from_numpy(data.mask).float()
    target = (torch.from_numpy(data.labels) - model.target_mean) / model.target_std
    model.train()
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(obs), generator=generator)
        total = 0.0
        for start in range(0, len(obs), batch):
            rows = order[start:start + batch]
            z, _ = model.standardized(obs[rows])
            error = ((z - target[rows, None]) ** 2).sum(dim=-1)
            loss = (error * mask[rows]).sum() / mask[rows].sum()
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            optimizer.step()
            total += loss.item() * len(rows)
        losses.append(total / len(obs))
    model.eval()
    return losses


@torch.no_grad()
def errors(model: DescriptionLSTM, data: Rollouts, steps: tuple[int, ...]) -> dict:
    """Per description component, the RMSE of the model's estimate and of the prior against the truth at each of
    ``steps`` (robot-episodes still running there), and over all steps."""
    estimate, _ = model(torch.from_numpy(data.obs))
    estimate = estimate.numpy()
    prior = model.target_mean.numpy()
    report = {}
    for name, index in [(f"step_{t}", t) for t in steps] + [("all_steps", None)]:
        rows = data.mask[:, index] if index is not None else data.mask
        est = estimate[:, index][rows] if index is not None else estimate[rows]
        truth = np.broadcast_to(data.labels[:, None], estimate.shape)
        truth = truth[:, index][rows] if index is not None else truth[rows]
        report[name] = {
            component: {"estimator": float(np.sqrt(np.mean((est[:, i] - truth[:, i]) ** 2))),
                        "prior": float(np.sqrt(np.mean((prior[i] - truth[:, i]) ** 2)))}
            for i, component in enumerate(DESCRIPTION_NAMES)
        }
    return report


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("checkpoints/estimated"))
    parser.add_argument("--iterations", type=int, default=3, help="DAgger iterations after the prior's rollouts")
    parser.add_argument("--envs", type=int, default=32, help="episodes per training scenario per iteration")
    parser.add_argument("--epochs", type=int, default=60, help="passes over the aggregated data per iteration")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = iter(range(10_000 + 100 * args.seed, 10_000 + 100 * (args.seed + 1), 2))  # training seeds, not eval's

    started = time.time()
    prior = prior_description(args.envs, next(seeds))
    data = collect_all(args.envs, ConstantEstimator(prior), next(seeds))
    model = DescriptionLSTM(hidden=args.hidden)
    model.set_statistics(data.obs[data.mask], data.labels)
    model.target_mean.copy_(torch.as_tensor(prior, dtype=torch.float32))
    log = [{"iteration": 0, "epoch": "", "loss": "", "rollout_success": json.dumps(data.success()),
            "episodes": len(data.outcomes), "seconds": round(time.time() - started)}]
    print(f"iteration 0 (prior): rollout success {log[-1]['rollout_success']}", flush=True)
    for iteration in range(1, args.iterations + 1):
        losses = fit(model, data, args.epochs, args.batch, args.lr, args.seed + iteration)
        log += [{"iteration": iteration, "epoch": e, "loss": loss, "rollout_success": "", "episodes": "",
                 "seconds": ""} for e, loss in enumerate(losses)]
        fresh = collect_all(args.envs, LearnedEstimator(model), next(seeds))
        data = Rollouts.join([data, fresh])
        log.append({"iteration": iteration, "epoch": "", "loss": "", "rollout_success": json.dumps(fresh.success()),
                    "episodes": len(fresh.outcomes), "seconds": round(time.time() - started)})
        print(f"iteration {iteration}: loss {losses[0]:.3f} -> {losses[-1]:.3f}, rollout success "
              f"{log[-1]['rollout_success']}", flush=True)
    losses = fit(model, data, args.epochs, args.batch, args.lr, args.seed + args.iterations + 1)
    log += [{"iteration": args.iterations + 1, "epoch": e, "loss": loss, "rollout_success": "", "episodes": "",
             "seconds": ""} for e, loss in enumerate(losses)]

    validation = collect_all(args.envs, LearnedEstimator(model), 20_000 + args.seed)
    report = {
        "training_scenarios": [str(path.relative_to(ESTIMATED_DIR.parents[1])) for path in TRAINING_SCENARIOS],
        "episodes": len(data.outcomes),
        "validation_episodes": len(validation.outcomes),
        "validation_rollout_success": validation.success(),
        "validation_rmse": errors(model, validation, (0, 60, 120, 239)), "prior": prior.tolist(),
        "names": list(DESCRIPTION_NAMES), "arguments": {k: str(v) for k, v in vars(args).items()},
        "seconds": round(time.time() - started),
    }
    save_estimator(args.out / "estimator.pt", model, report)
    with open(args.out / "training_log.csv", "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(log[0]))
        writer.writeheader()
        writer.writerows(log)
    (args.out / "training_report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"validation rollout success {report['validation_rollout_success']}; wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
