"""Training runs: the three DeReCo stages and the end-to-end MAPPO baselines (paper, Method section).

DeReCo, one call of :func:`train` (``hybrid-transport train --method dereco``):

1. **Stage 1, teacher with privileged information.** MAPPO trains the actor pi(a | o_i, p) and the critic
   V(o_i, o_j, p) (the networks of MAPPO w PI) for ``(1 - stage3_fraction) * steps`` environment steps.
2. **Stage 2, adaptive encoder.** *Data collection*: the stage-1 policy is rolled out on objects the scenario
   samples (shape from the training set, mass, friction and table height uniform) for ``stage2_episodes``
   episodes, recording for each robot i and step t the pair (o_t^i, g_t^i), g = ReLU(W_e [o, p] + b_e) the
   stage-1 encoder's output. Actions are *sampled* from the stage-1 Gaussian, as in training: stage 3 runs the
   stochastic policy, so the encoder must know the states that exploration visits, not only the mean path.
   *Supervised learning*: a one-layer LSTM of 128 units with a linear read-out (:class:`LSTMEncoder`) reads each
   robot's observation history from the start of its episode and is trained on

       L(psi) = (1 / sum_s |T_s|) sum_s sum_{t in T_s} (1/128) || e_psi(o_1..o_t) - g_t ||^2

   over the training episodes s (full-episode back-propagation through time, Adam, gradient norm clipped to 1).
   A held-out set of whole episodes (``stage2_validation_fraction``; both robots of an episode stay on the same
   side of the split, their observations being correlated) gives the validation loss after every epoch; the
   weights of the epoch with the lowest validation loss are kept. The loss of predicting the training targets'
   mean, i.e. their variance averaged over the features, is reported beside it as the baseline to beat.
3. **Stage 3, fine-tuning.** The actor is the stage-1 actor with its encoder replaced by the stage-2 LSTM,
   frozen (``MAPPOConfig.freeze_actor_encoder``: the encoder's parameters are bit-identical at the end); the
   critic V(o_i, o_j, p) and its value normalizer start from stage 1. MAPPO fine-tunes for
   ``stage3_fraction * steps`` environment steps; optimizers start afresh.

Each stage writes its result atomically when it finishes (``stage1.pt``, ``stage2.pt``, ``policy.pt``: see
:mod:`learning.checkpoints`), and the MAPPO stages write ``latest.pt`` every ``checkpoint_every`` iterations.
Rerunning the same command skips the finished stages and continues the unfinished one from ``latest.pt``
(stage 2, a few minutes with the default budget, is redone from its start).

The five baselines (:mod:`learning.methods`) are one MAPPO run each, resumable in the same way.

Seeds: a run with seed K draws its training episodes from seeds ``TRAINING_SEED_BASE + SEEDS_PER_RUN * K + j``,
j in [0, 50 000) for the stage-1/end-to-end iterations (the trainer resets with ``config.seed + iteration``),
``STAGE2_SEED_OFFSET`` for the stage-2 collection and [``STAGE3_SEED_OFFSET``, ``SEEDS_PER_RUN``) for stage 3;
checkpoints list these ranges so that evaluation can refuse overlapping seeds (the shipped evaluation scenarios
use seeds below 10^6, training seeds are at least 10^9). Network initialisation uses ``torch.manual_seed(K)``.

MAPPO settings changed from the reference defaults, each with its measurement in a comment below:
:data:`TWO_CORE_OVERRIDES` (throughput on 2 cores) and :data:`ENTROPY_COEF`. Two options change how training
explores: ``init_log_std`` (``--init-log-std``, default :data:`INIT_LOG_STD`; the reference's is 0) and
``expert_start_fraction`` (``--expert-starts``, default :data:`EXPERT_START_FRACTION`; 0 turns it off): that share of the episodes of an end-to-end run or of DeReCo's
stage 1 starts from states along successful scripted-controller episodes (:mod:`learning.expert_starts`; their
seeds are ``EXPERT_START_SEED_OFFSET`` and listed in the checkpoints). Stages 2 and 3 always start at home.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from hybrid_transport.env import TransportEnv
from hybrid_transport.scenario import Scenario
from learning.checkpoints import LATEST, POLICY, STAGE1, STAGE2, check_run_settings, load_checkpoint, save_checkpoint
from learning.env_protocol import MultiAgentVecEnv
from learning.mappo import MAPPOConfig, MAPPOTrainer
from learning.methods import MethodSpec, actor_from_spec, actor_spec, build_networks, get_method
from learning.networks import HIDDEN_SIZE, Actor, Critic, FeedForwardEncoder, LSTMEncoder
from learning.training_log import LOG_COLUMNS, RolloutMonitor, TrainingLog

# MAPPO settings for this 2-core machine, changed from the reference defaults (rollout_length 200, ppo_epochs 15,
# num_minibatches 1). Measured on the train scenario (32 environments, 1 torch thread): with the machine otherwise
# idle the reference settings spend 2.0-2.3 s updating per 1.85 s of rollout (6400 env steps), about 1650
# env-steps/s; these spend 0.3-0.4 s per 1.0-1.2 s of rollout (3200 env steps), about 2300 env-steps/s. Sharing
# the cores with a training run, `hybrid-transport bench train` (which reruns the comparison) gave 1237 against
# 2259 env-steps/s (x1.83). The update is a fifth of an iteration instead of half; the policy is updated twice as
# often per environment step (the environment, not the network, is the cost here) with 20 Adam steps per
# iteration instead of 15, each sample being reused 5 times instead of 15, on minibatches of 1600 rows. 100 steps
# is a multiple of the recurrent chunk length 10 and bootstraps GAE across iteration boundaries as 200 does.
TWO_CORE_OVERRIDES: dict[str, int] = {"rollout_length": 100, "ppo_epochs": 5, "num_minibatches": 4}

# Entropy bonus 0 instead of the reference 0.01. Measured on the train scenario (stage 1, seed 0): with 0.01 every
# action dimension's std rose steadily, from 1.0 to 1.36-1.66 (log_std 0.31-0.50) within 240 iterations
# (770k env steps), while no episode succeeded and 88 % never lifted the object. Actions are clipped to [-1, 1],
# so extra noise costs the policy little and the bonus alone drives the std up, towards random bang-bang
# commands (the gripper torque included) that cannot hold a grasp. Continuous-control PPO in Isaac Gym / Isaac
# Lab, where the paper trained, commonly uses no entropy bonus; the policy's std then follows the advantages.
# With 0 (same seed, same 230 iterations) the std fell to 0.58-0.86 and the mean per-step reward of iterations
# 200-230 was 2.15 against 1.87 with 0.01 (neither run had a success yet: an early reading, not a verdict).
ENTROPY_COEF = 0.0

# Initial log-std of the actor's Gaussian: 0 (sigma = 1) is the reference implementation's. Measured with
# `hybrid-transport bench noise --json` (the scripted controller with Gaussian noise added to its executed
# commands, 12 episodes per seen object and configuration): noise-free it succeeds in 1.00; sigma = 0.3 on a
# single action dimension brings that to 0.08 (base), 0.94 (arm_lift), 0.17 (arm_flex), 0.03 (wrist_flex) and 0.33
# (gripper), mostly by drops; sigma = 0.1 on all six to 0.81. A policy exploring with sigma = 1 shakes every grasp
# loose, so it can hardly find out that lifting pays. We start at sigma = exp(-1.6) = 0.2 (the learned log-std then
# falls on its own: to about 0.13 within 1 M steps of the run shipped in checkpoints/dereco_seed0).
INIT_LOG_STD = -1.6

# Share of the training episodes (end-to-end runs, DeReCo stage 1) that start from expert states
# (learning/expert_starts.py). With 0.5, the init log-std above and the squeeze-based grasp reward
# (hybrid_transport/rewards.py), the stage-1 policy of checkpoints/dereco_seed0 succeeded in 0.90 of 30 deterministic
# seen-object episodes after 1.7 M steps (13 minutes); the first run (sigma = 1, no expert starts, a grasp reward
# that pressing satisfied) had 0.00 after 6.4 M. The three changes came together; they have not been ablated one by
# one. 0 restores the reference behaviour (every episode from the initial state).
EXPERT_START_FRACTION = 0.5

TRAINING_SEED_BASE = 1_000_000_000
SEEDS_PER_RUN = 100_000
STAGE2_SEED_OFFSET = 50_000
EXPERT_START_SEED_OFFSET = 55_000
STAGE3_SEED_OFFSET = 60_000
MAX_RUN_SEED = (2**31 - 1 - TRAINING_SEED_BASE) // SEEDS_PER_RUN - 1
ENCODER_MAX_GRAD_NORM = 1.0

STAGE1_NAME, STAGE3_NAME, END_TO_END_NAME = "stage1", "stage3", "mappo"


@dataclass(frozen=True)
class TrainSettings:
    """Everything one ``hybrid-transport train`` run needs besides the scenario (defaults: this machine's)."""

    method: str
    steps: int  # MAPPO environment steps: the whole run (DeReCo: stage 1 + stage 3)
    seed: int = 0
    num_envs: int | None = None  # default: the scenario's sim.num_envs
    rollout_length: int = TWO_CORE_OVERRIDES["rollout_length"]
    ppo_epochs: int = TWO_CORE_OVERRIDES["ppo_epochs"]
    num_minibatches: int = TWO_CORE_OVERRIDES["num_minibatches"]
    entropy_coef: float = ENTROPY_COEF
    checkpoint_every: int = 1  # iterations between checkpoints of the running stage
    stage3_fraction: float = 0.2
    stage2_episodes: int = 256
    stage2_epochs: int = 40
    stage2_batch_size: int = 32  # robot sequences per Adam step
    stage2_lr: float = 1e-3
    stage2_validation_fraction: float = 0.1
    init_log_std: float = INIT_LOG_STD
    expert_start_fraction: float = EXPERT_START_FRACTION  # share of MAPPO-stage episodes started from expert states
    expert_start_episodes: int = 64
    progress: bool = True

    def __post_init__(self) -> None:
        get_method(self.method)
        for name in ("steps", "rollout_length", "ppo_epochs", "num_minibatches", "checkpoint_every",
                     "stage2_episodes", "stage2_epochs", "stage2_batch_size"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.num_envs is not None and self.num_envs <= 0:
            raise ValueError(f"num_envs must be positive, got {self.num_envs}")
        if not 0 <= self.seed <= MAX_RUN_SEED:
            raise ValueError(f"seed must be in [0, {MAX_RUN_SEED}], got {self.seed}")
        if not 0.0 < self.stage3_fraction < 1.0:
            raise ValueError(f"stage3_fraction must be in (0, 1), got {self.stage3_fraction}")
        if not 0.0 < self.stage2_validation_fraction < 1.0:
            raise ValueError(f"stage2_validation_fraction must be in (0, 1), got {self.stage2_validation_fraction}")
        if self.stage2_episodes < 2:
            raise ValueError("stage2_episodes must be at least 2 (one training and one validation episode)")
        if self.entropy_coef < 0.0:
            raise ValueError(f"entropy_coef must be >= 0, got {self.entropy_coef}")
        if not 0.0 <= self.expert_start_fraction <= 1.0:
            raise ValueError(f"expert_start_fraction must be in [0, 1], got {self.expert_start_fraction}")
        if self.expert_start_episodes <= 0:
            raise ValueError(f"expert_start_episodes must be positive, got {self.expert_start_episodes}")
        if not math.isfinite(self.init_log_std):
            raise ValueError(f"init_log_std must be finite, got {self.init_log_std}")
        if not self.stage2_lr > 0.0:
            raise ValueError(f"stage2_lr must be positive, got {self.stage2_lr}")

    @property
    def seed_base(self) -> int:
        return TRAINING_SEED_BASE + SEEDS_PER_RUN * self.seed

    def mappo_config(self, seed: int, *, freeze_actor_encoder: bool = False) -> MAPPOConfig:
        return MAPPOConfig(rollout_length=self.rollout_length, ppo_epochs=self.ppo_epochs,
                           num_minibatches=self.num_minibatches, entropy_coef=self.entropy_coef,
                           freeze_actor_encoder=freeze_actor_encoder,
                           seed=seed)

    def stage_steps(self) -> tuple[int, int]:
        """(stage-1 steps, stage-3 steps) of a DeReCo run; they add up to ``steps``."""
        stage3 = int(round(self.stage3_fraction * self.steps))
        return self.steps - stage3, stage3

    def record(self, scenario: Scenario, num_envs: int) -> dict[str, Any]:
        """The settings stored in run.json (a resumed run must agree except for :data:`FREE_SETTINGS`)."""
        record = dataclasses.asdict(self)
        record.pop("progress")
        record.update(num_envs=num_envs, scenario=scenario.name, scenario_file=scenario.source)
        return record


#: settings a resumed run may change: budgets, how often to checkpoint, and where the scenario file is
FREE_SETTINGS = ("steps", "stage3_fraction", "checkpoint_every", "scenario_file")


# ------------------------------------------------------------------------------------------- checkpoint dicts


def policy_state(
    *,
    method: str,
    stage: str,
    actor: Actor,
    spec: dict[str, Any],
    scenario: Scenario,
    seed: int,
    env_steps: int,
    total_env_steps: int,
    seed_ranges: list[list[int]],
    wall_time_s: float,
    trainer: MAPPOTrainer | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """A policy checkpoint (see :mod:`learning.checkpoints`), with the trainer's state for resuming if given."""
    state: dict[str, Any] = {
        "method": method,
        "stage": stage,
        "actor": actor.state_dict(),
        "actor_spec": dict(spec),
        "one_hot_shapes": list(scenario.objects.one_hot_shapes),
        "priv_dim": int(spec["priv_dim"]),
        "scenario": scenario.name,
        "seed": seed,
        "env_steps": int(env_steps),
        "total_env_steps": int(total_env_steps),
        "training_seed_ranges": [list(map(int, r)) for r in seed_ranges],
        "wall_time_s": float(wall_time_s),
        **extra,
    }
    if trainer is not None:
        state["trainer"] = trainer.state_dict()
    return state


def _without_trainer(state: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in state.items() if key not in ("trainer", "format")}


# -------------------------------------------------------------------------------------------- MAPPO stages


@dataclass(frozen=True)
class StageContext:
    """What a MAPPO stage shares with the rest of the run."""

    run_dir: Path
    scenario: Scenario
    settings: TrainSettings
    env: RolloutMonitor
    steps_before: int = 0  # environment steps of earlier stages (for the log's total_env_steps)
    seed_ranges_before: tuple[tuple[int, int], ...] = ()


def run_mappo_stage(
    context: StageContext,
    *,
    stage: str,
    actor: Actor,
    critic: Critic,
    spec: dict[str, Any],
    config: MAPPOConfig,
    target_steps: int,
    seed_budget: int,
    initialize: Callable[[MAPPOTrainer], None] | None = None,
) -> dict[str, Any]:
    """Train until ``target_steps`` environment steps (rounded up to whole iterations); return the final state.

    Resumes from ``latest.pt`` when it holds this ``stage``; otherwise ``initialize`` (if given) prepares the new
    trainer (stage 3 loads the stage-1 critic into it). ``seed_budget`` is the number of episode seeds
    (``config.seed + iteration``) the stage may use before it would reach another stage's. Logs to ``<stage>_log.csv`` and checkpoints
    ``latest.pt`` every ``checkpoint_every`` iterations and after the last one.
    """
    settings, env = context.settings, context.env
    trainer = MAPPOTrainer(env, actor, critic, config)
    latest = context.run_dir / LATEST
    wall_time = 0.0
    if latest.is_file() and (state := load_checkpoint(latest))["stage"] == stage:
        trainer.load_state_dict(state["trainer"])
        wall_time = float(state["wall_time_s"])
    elif initialize is not None:
        initialize(trainer)
    log = TrainingLog(context.run_dir / f"{stage}_log.csv", LOG_COLUMNS, key="iteration")
    log.open(resume_after=trainer.iteration)

    steps_per_iteration = env.num_envs * config.rollout_length
    iterations = max(1, math.ceil(target_steps / steps_per_iteration))
    if iterations > seed_budget:
        raise ValueError(f"{stage} needs {iterations} iterations, more than its {seed_budget} training seeds: "
                         f"lower --steps or raise --num-envs / --rollout-length")
    seed_range = (config.seed, config.seed + iterations)
    seed_ranges = [*context.seed_ranges_before, seed_range]

    def snapshot() -> dict[str, Any]:
        return policy_state(method=settings.method, stage=stage, actor=actor, spec=spec, scenario=context.scenario,
                            seed=settings.seed, env_steps=trainer.env_steps,
                            total_env_steps=context.steps_before + trainer.env_steps, seed_ranges=seed_ranges,
                            wall_time_s=wall_time, trainer=trainer, iteration=trainer.iteration,
                            target_iterations=iterations)

    env.pop()  # start the statistics afresh (stage 2's collection also ran through the monitor)
    description = f"{settings.method} {stage}"
    with tqdm(total=iterations * steps_per_iteration, initial=trainer.env_steps, desc=description, unit="step",
              unit_scale=True, dynamic_ncols=True, disable=not settings.progress) as bar:
        while trainer.iteration < iterations:
            start = time.perf_counter()
            stats = trainer.train_iteration()
            stats.update(context.env.pop())
            wall_time += time.perf_counter() - start
            stats.update(total_env_steps=context.steps_before + trainer.env_steps, wall_time_s=wall_time)
            log.append(stats)
            bar.update(steps_per_iteration)
            bar.set_postfix({"env-steps/s": f"{stats['env_steps_per_s']:.0f}", "reward": f"{stats['mean_reward']:.2f}",
                             "track": f"{stats['tracking_reward']:.3f}", "success": f"{stats['success']:.2f}"})
            if trainer.iteration % settings.checkpoint_every == 0 or trainer.iteration == iterations:
                save_checkpoint(latest, snapshot())
    return snapshot()


# ------------------------------------------------------------------------------------------------- stage 2


@dataclass(frozen=True)
class EncoderDataset:
    """Robot sequences of one episode each, time-major and zero-padded to the longest episode.

    ``obs`` (L, S, obs_dim), ``targets`` (L, S, g_dim) the stage-1 representations, ``mask`` (L, S) True on the
    steps that exist, ``episode`` (S,) the episode each sequence belongs to (2 sequences per episode).
    """

    obs: torch.Tensor
    targets: torch.Tensor
    mask: torch.Tensor
    episode: torch.Tensor

    @property
    def num_sequences(self) -> int:
        return self.obs.shape[1]

    @property
    def num_steps(self) -> int:
        return int(self.mask.sum())

    def select(self, sequences: torch.Tensor) -> EncoderDataset:
        return EncoderDataset(self.obs[:, sequences], self.targets[:, sequences], self.mask[:, sequences],
                              self.episode[sequences])

    def split(self, validation_fraction: float, generator: torch.Generator) -> tuple[EncoderDataset, EncoderDataset]:
        """(training, validation) by whole episodes; at least one episode on each side."""
        episodes = torch.unique(self.episode)
        if len(episodes) < 2:
            raise ValueError("the stage-2 dataset needs at least 2 episodes to hold one out for validation")
        held_out = min(len(episodes) - 1, max(1, round(validation_fraction * len(episodes))))
        shuffled = episodes[torch.randperm(len(episodes), generator=generator)]
        validation = torch.isin(self.episode, shuffled[:held_out])
        return self.select((~validation).nonzero().flatten()), self.select(validation.nonzero().flatten())


@torch.no_grad()
def collect_encoder_dataset(env: MultiAgentVecEnv, teacher: Actor, episodes: int, seed: int) -> EncoderDataset:
    """Roll out the stage-1 ``teacher`` (sampled actions) until ``episodes`` episodes ended; record (o, g) pairs."""
    if not isinstance(teacher.encoder, FeedForwardEncoder) or not teacher.encoder.uses_priv:
        raise ValueError("the stage-2 teacher must be a stage-1 actor with a feed-forward encoder of (o, p)")
    n, a = env.num_envs, env.num_agents
    generator = torch.Generator().manual_seed(seed)
    output = env.reset(seed=seed)
    step_obs: list[np.ndarray] = []
    step_targets: list[np.ndarray] = []
    episode_start = np.zeros(n, dtype=np.int64)
    finished: list[tuple[np.ndarray, np.ndarray]] = []
    no_state, no_starts = teacher.initial_state(n * a), torch.zeros(1, n * a, dtype=torch.bool)
    while len(finished) < episodes:
        obs = torch.as_tensor(output.obs, dtype=torch.float32).reshape(n * a, -1)
        priv = torch.as_tensor(output.priv, dtype=torch.float32).repeat_interleave(a, dim=0)
        step_obs.append(output.obs.copy())
        step_targets.append(teacher.encode(obs, priv).reshape(n, a, -1).numpy())
        mean, _ = teacher(obs[None], priv[None], no_state, no_starts)
        actions = mean[0] + torch.exp(teacher.log_std) * torch.randn(mean.shape[1:], generator=generator)
        output = env.step(actions.clamp(-1.0, 1.0).reshape(n, a, -1).numpy())
        assert output.done is not None
        t = len(step_obs)
        for k in np.flatnonzero(output.done):
            episode_obs = np.stack([s[k] for s in step_obs[episode_start[k] : t]])  # (L, A, obs_dim)
            episode_targets = np.stack([s[k] for s in step_targets[episode_start[k] : t]])
            finished.append((episode_obs, episode_targets))
            episode_start[k] = t
    finished = finished[:episodes]
    length = max(obs.shape[0] for obs, _ in finished)
    sequences = len(finished) * a
    obs_dim, g_dim = finished[0][0].shape[-1], finished[0][1].shape[-1]
    dataset_obs = torch.zeros(length, sequences, obs_dim)
    dataset_targets = torch.zeros(length, sequences, g_dim)
    mask = torch.zeros(length, sequences, dtype=torch.bool)
    for e, (episode_obs, episode_targets) in enumerate(finished):
        steps = episode_obs.shape[0]
        dataset_obs[:steps, e * a : (e + 1) * a] = torch.from_numpy(episode_obs)
        dataset_targets[:steps, e * a : (e + 1) * a] = torch.from_numpy(episode_targets)
        mask[:steps, e * a : (e + 1) * a] = True
    episode = torch.arange(len(finished)).repeat_interleave(a)
    return EncoderDataset(dataset_obs, dataset_targets, mask, episode)


def encoder_loss(encoder: LSTMEncoder, data: EncoderDataset) -> torch.Tensor:
    """Masked MSE between e_psi(o_1..o_t) and g_t, averaged over the existing steps and the g features."""
    length, batch = data.mask.shape
    starts = torch.zeros(length, batch, dtype=torch.bool)
    starts[0] = True
    predicted, _ = encoder(data.obs, None, encoder.initial_state(batch), starts)
    error = (predicted - data.targets).square().mean(dim=-1)
    return (error * data.mask).sum() / data.mask.sum()


def mean_target_loss(train: EncoderDataset, validation: EncoderDataset) -> float:
    """Validation MSE of the constant prediction mean(g) over the training steps: the baseline to beat."""
    mean = train.targets[train.mask].mean(dim=0)
    error = (validation.targets - mean).square().mean(dim=-1)
    return float((error * validation.mask).sum() / validation.mask.sum())


def train_adaptive_encoder(
    dataset: EncoderDataset,
    *,
    epochs: int,
    batch_size: int,
    lr: float,
    validation_fraction: float,
    seed: int,
    log: TrainingLog | None = None,
    progress: bool = False,
) -> tuple[LSTMEncoder, dict[str, float]]:
    """Fit an :class:`LSTMEncoder` to the dataset (module doc, stage 2); return the best-validation encoder and
    its losses: ``validation_loss`` (best), ``best_epoch``, ``initial_validation_loss``, ``mean_target_loss``."""
    generator = torch.Generator().manual_seed(seed)
    train, validation = dataset.split(validation_fraction, generator)
    torch.manual_seed(seed)
    encoder = LSTMEncoder(dataset.obs.shape[-1], HIDDEN_SIZE, dataset.targets.shape[-1])
    optimizer = torch.optim.Adam(encoder.parameters(), lr=lr)
    with torch.no_grad():
        initial = float(encoder_loss(encoder, validation))
    best_loss, best_epoch, best_state = initial, 0, copy.deepcopy(encoder.state_dict())
    for epoch in tqdm(range(1, epochs + 1), desc="stage2 encoder", unit="epoch", disable=not progress):
        order = torch.randperm(train.num_sequences, generator=generator)
        weighted_loss, steps = 0.0, 0
        for begin in range(0, train.num_sequences, batch_size):
            batch = train.select(order[begin : begin + batch_size])
            loss = encoder_loss(encoder, batch)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(encoder.parameters(), ENCODER_MAX_GRAD_NORM)
            optimizer.step()
            weighted_loss += loss.item() * batch.num_steps
            steps += batch.num_steps
        with torch.no_grad():
            validation_loss = float(encoder_loss(encoder, validation))
        if validation_loss < best_loss:
            best_loss, best_epoch, best_state = validation_loss, epoch, copy.deepcopy(encoder.state_dict())
        if log is not None:
            log.append({"epoch": epoch, "train_loss": weighted_loss / steps, "validation_loss": validation_loss})
    encoder.load_state_dict(best_state)
    losses = {"validation_loss": best_loss, "best_epoch": float(best_epoch), "initial_validation_loss": initial,
              "mean_target_loss": mean_target_loss(train, validation)}
    return encoder, losses


STAGE2_LOG_COLUMNS = ("epoch", "train_loss", "validation_loss")


def run_stage2(context: StageContext, stage1: dict[str, Any]) -> dict[str, Any]:
    """Collect the stage-2 data with the stage-1 policy and fit the adaptive encoder; return stage2.pt's dict."""
    settings = context.settings
    start = time.perf_counter()
    teacher = actor_from_spec(stage1["actor_spec"])
    teacher.load_state_dict(stage1["actor"])
    seed = settings.seed_base + STAGE2_SEED_OFFSET
    dataset = collect_encoder_dataset(context.env, teacher, settings.stage2_episodes, seed)
    log = TrainingLog(context.run_dir / "stage2_log.csv", STAGE2_LOG_COLUMNS, key="epoch")
    log.open(resume_after=0)
    encoder, losses = train_adaptive_encoder(
        dataset, epochs=settings.stage2_epochs, batch_size=settings.stage2_batch_size, lr=settings.stage2_lr,
        validation_fraction=settings.stage2_validation_fraction, seed=settings.seed, log=log,
        progress=settings.progress)
    collected_steps = int(dataset.mask[:, :: context.env.num_agents].sum())  # steps of the recorded episodes
    return {
        "method": settings.method,
        "stage": "stage2",
        "encoder": encoder.state_dict(),
        "encoder_spec": {"obs_dim": encoder.obs_dim, "hidden_size": encoder.hidden_size, "out_dim": encoder.out_dim},
        "losses": losses,
        "episodes": settings.stage2_episodes,
        "env_steps": collected_steps,
        "seed_range": [seed, seed + 1],
        "wall_time_s": time.perf_counter() - start,
    }


# ------------------------------------------------------------------------------------------------- stage 3


def stage3_actor(stage1_actor: Actor, encoder: LSTMEncoder) -> Actor:
    """The stage-1 actor (copied) with its encoder replaced by (a copy of) the adaptive encoder."""
    actor = copy.deepcopy(stage1_actor)
    actor.replace_encoder(copy.deepcopy(encoder))
    return actor


def encoder_from_state(stage2: dict[str, Any]) -> LSTMEncoder:
    spec = stage2["encoder_spec"]
    encoder = LSTMEncoder(int(spec["obs_dim"]), int(spec["hidden_size"]), int(spec["out_dim"]))
    encoder.load_state_dict(stage2["encoder"])
    return encoder


# ------------------------------------------------------------------------------------------------ the run


def train(scenario: Scenario, settings: TrainSettings, run_dir: str | Path) -> Path:
    """Run (or resume) the training of ``settings.method`` in ``run_dir``; return the finished policy's path."""
    run_dir = Path(run_dir)
    method = get_method(settings.method)
    num_envs = settings.num_envs if settings.num_envs is not None else scenario.sim.num_envs
    check_run_settings(run_dir, settings.record(scenario, num_envs), FREE_SETTINGS)
    policy_path = run_dir / POLICY
    if policy_path.is_file():
        return policy_path
    env = RolloutMonitor(TransportEnv(scenario, num_envs=num_envs))
    try:
        context = StageContext(run_dir, scenario, settings, env)
        final = _train_dereco(context, method) if method.staged else _train_end_to_end(context, method)
    finally:
        env.close()
    save_checkpoint(policy_path, _without_trainer(final))
    return policy_path


def expert_start_seed_range(settings: TrainSettings) -> tuple[int, int]:
    """Episode seeds of the expert runs that give the start states (one batch, seeded once)."""
    seed = settings.seed_base + EXPERT_START_SEED_OFFSET
    return seed, seed + 1


def use_expert_starts(context: StageContext, enabled: bool) -> tuple[tuple[int, int], ...]:
    """Install (or remove) the expert start states of :mod:`learning.expert_starts` in the training environment.

    Returns the seed ranges used (empty when disabled). The snapshots are not stored in checkpoints: they are
    recorded again, identically, from their fixed seed when a run resumes.
    """
    settings = context.settings
    env = context.env.env
    if not isinstance(env, TransportEnv):
        raise TypeError("expert start states need the TransportEnv itself inside the rollout monitor")
    if not enabled or settings.expert_start_fraction == 0.0:
        env.set_start_states((), 0.0)
        return ()
    from controllers.oracle import OracleController
    from learning.expert_starts import record_expert_starts

    seed_range = expert_start_seed_range(settings)
    snapshots, stats = record_expert_starts(context.scenario, OracleController(context.scenario.sim.control_period),
                                            settings.expert_start_episodes, seed_range[0], num_envs=env.num_envs)
    if not snapshots:
        raise RuntimeError(f"the oracle controller succeeded in none of {settings.expert_start_episodes} episodes: "
                           "no expert start states to train from")
    if settings.progress:
        print(f"expert start states: {len(snapshots)} snapshots from {stats['success']:.2f} successful oracle "
              f"episodes; {settings.expert_start_fraction:.2f} of the training episodes start from one")
    env.set_start_states(snapshots, settings.expert_start_fraction)
    return (seed_range,)


def _train_end_to_end(context: StageContext, method: MethodSpec) -> dict[str, Any]:
    torch.manual_seed(context.settings.seed)
    actor, critic, spec = build_networks(method, context.env, init_log_std=context.settings.init_log_std)
    context = dataclasses.replace(context, seed_ranges_before=use_expert_starts(context, True))
    config = context.settings.mappo_config(context.settings.seed_base)
    return run_mappo_stage(context, stage=END_TO_END_NAME, actor=actor, critic=critic, spec=spec, config=config,
                           target_steps=context.settings.steps, seed_budget=STAGE2_SEED_OFFSET)


def _train_dereco(context: StageContext, method: MethodSpec) -> dict[str, Any]:
    settings, run_dir = context.settings, context.run_dir
    stage1_steps, stage3_steps = settings.stage_steps()
    if not (run_dir / STAGE1).is_file():
        expert_ranges = use_expert_starts(context, True)
        torch.manual_seed(settings.seed)
        actor, critic, spec = build_networks(method, context.env, init_log_std=settings.init_log_std)
        stage1_context = dataclasses.replace(context, seed_ranges_before=expert_ranges)
        state = run_mappo_stage(stage1_context, stage=STAGE1_NAME, actor=actor, critic=critic, spec=spec,
                                config=settings.mappo_config(settings.seed_base), target_steps=stage1_steps,
                                seed_budget=STAGE2_SEED_OFFSET)
        save_checkpoint(run_dir / STAGE1, state)
    # Stages 2 and 3 start every episode from the scene's initial state: the LSTM encoder reads whole episodes
    # from their first step, as it will when the policy is deployed.
    use_expert_starts(context, False)
    stage1 = load_checkpoint(run_dir / STAGE1)

    if not (run_dir / STAGE2).is_file():
        save_checkpoint(run_dir / STAGE2, run_stage2(context, stage1))
    stage2 = load_checkpoint(run_dir / STAGE2)

    teacher = actor_from_spec(stage1["actor_spec"])
    teacher.load_state_dict(stage1["actor"])
    actor = stage3_actor(teacher, encoder_from_state(stage2))
    _, critic, _ = build_networks(method, context.env)  # the stage-1 critic's architecture; weights below
    spec = actor_spec(context.env, uses_priv=False, recurrent=True)

    def initialize(trainer: MAPPOTrainer) -> None:
        trainer.critic.load_state_dict(stage1["trainer"]["critic"])
        if trainer.value_norm is not None:
            trainer.value_norm.load_state_dict(stage1["trainer"]["value_norm"])

    stage3_context = dataclasses.replace(
        context,
        steps_before=int(stage1["env_steps"]) + int(stage2["env_steps"]),
        seed_ranges_before=(*map(tuple, stage1["training_seed_ranges"]), tuple(stage2["seed_range"])),
    )
    config = settings.mappo_config(settings.seed_base + STAGE3_SEED_OFFSET, freeze_actor_encoder=True)
    return run_mappo_stage(stage3_context, stage=STAGE3_NAME, actor=actor, critic=critic, spec=spec, config=config,
                           target_steps=stage3_steps, seed_budget=SEEDS_PER_RUN - STAGE3_SEED_OFFSET,
                           initialize=initialize)

