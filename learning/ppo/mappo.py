"""MAPPO trainer: collect a rollout, compute GAE advantages, run clipped-PPO minibatch epochs (paper, Preliminary).

One iteration, top to bottom:

1. ``collect_rollout``: T steps of N environments. Each (env, agent) pair is a row of the batch for the shared
   actor; actions a ~ N(mu(o_i, p_i), sigma^2) are sampled, stored unclipped (their log-probabilities are those of
   the Gaussian) and sent to the environment clipped to [-1, 1]. With ``team_reward`` (default, the paper's
   R_hat = (1/n) sum_i R^i) each agent's reward is replaced by the agents' mean. Values V(o_i, o_j, p_i) are
   computed for the whole rollout at once afterwards, as are the bootstrap values of truncated episodes (from
   ``info["final_critic_obs"]``); then GAE gives advantages and returns (see :mod:`learning.ppo.returns`).
2. ``update``: the value normalizer absorbs the returns (once per iteration) and advantages are normalized
   over the rollout. For ``ppo_epochs`` epochs the rollout is shuffled into ``num_minibatches`` minibatches of
   chunks (chunk length 1 for a feed-forward actor; ``chunk_length`` for a recurrent one: truncated BPTT from
   the stored state at each chunk start, resets at episode starts), and actor and critic take one Adam step
   each, their gradients clipped to ``max_grad_norm`` separately (as the reference implementation does).
   The critic regresses normalize(R); its clip window is centred on its own output at collection time, in
   output space, so that renormalizing the targets cannot put the window far from the current prediction
   (where the clipped term would bind everywhere and freeze the critic).

Step size (``lr_schedule``, ``kl_stop``, ``min_log_std``; :class:`PPOSettings`). After the epochs of an
iteration the actor is replayed on the whole rollout, giving the KL the update actually made,
``update_kl`` ~ mean((rho - 1) - log rho), rho = pi_new / pi_old (the minibatch ``approx_kl`` is measured before
each step and so reads low). With ``kl_adaptive`` the actor's learning rate eta follows it, once per iteration
(the rule of rsl_rl, which Isaac Lab uses, applied to the update's KL instead of each minibatch's):

    eta <- max(eta / 1.5, min_lr)   if update_kl > 2 kl_target,
    eta <- min(1.5 eta, max_lr)     if update_kl < kl_target / 2.

Why not per minibatch, as rsl_rl does: the first minibatch of every iteration sees KL = 0 (the policy has not
moved yet), so that rule raises eta at least once per iteration whatever the update did; measured on the train
scenario (MAPPO w PI from scratch, 16 iterations), it drove eta from 5e-4 to 3.9e-3 and one iteration's
minibatch KL to 0.115, where the constant rate stayed below 0.013; continuing a trained policy it swung eta
between 6.6e-5 and 2.2e-4 from one iteration to the next (figures for this rule: learning/runs/experiment.py). eta
persists across iterations (it is in the checkpoint). ``kl_stop`` (off at 0) ends an iteration's epochs once one epoch's
mean minibatch KL exceeds it. The stage runner multiplies the rates by a factor per iteration
(:meth:`MAPPOTrainer.set_lr_factors`: the linear schedule, stage 3's warm-up). After every actor step the log-std is
clamped to at least ``min_log_std``.

Input normalization: after the epochs of an iteration the actor's and the critic's running input statistics
(:mod:`learning.ppo.input_norm`) absorb the rollout's inputs; the actor's do not with ``freeze_actor_encoder``.

Recurrent state: the actor state of every row persists across steps and iterations; a row's state is reset to
zero when its episode starts (the encoder does this from the ``episode_starts`` mask).

Stage 3: ``freeze_actor_encoder`` sets requires_grad False on the actor's encoder before the optimizer is built,
so the encoder is excluded from the optimizer and stays bit-identical while the rest of the actor trains.

Cost. An update of the training defaults (3,200 steps x 2 agents, 5 epochs of 4 minibatches of 1,600 rows) is
mostly the two networks' forward and backward passes (about 80 % of its single-thread CPU time, torch.profiler:
matrix products at the one-core MKL rate; Adam, gradient clipping, losses and minibatch gathering the rest). Three
things make it cheaper while computing exactly the same numbers (bit-identical parameters, pinned by
tests/test_mappo.py against tests/data/mappo_reference.npz):

- the actor's and the critic's step of a minibatch share nothing (separate parameters, losses, clipping and
  optimizers; neither draws random numbers), so the critic's runs on a second Python thread while the actor's
  runs on the calling one; torch releases the GIL in its kernels, and the physics' threads are idle during the
  update, so the two use both cores. Each thread computes what it computed in sequence. (A second torch intra-op
  thread would also use the core but splits the matrix products' sums and so changes the LSTM's results.)
- Adam runs its foreach kernels (the same arithmetic as the per-tensor loop, in fewer calls);
- minibatches are gathered with ``index_select`` (:meth:`learning.ppo.buffer.Minibatch.select`).

Measured on one recorded rollout of the train scenario (dereco.toml settings; machine shared with other jobs, DAQP
calibration 18-30 us per solve): MAPPO w PI 0.65-0.70 s per update before, 0.43-0.47 s with a core free; MAPPO
w/o PI + LSTM 1.02 s -> 0.77 s; stage 3's frozen LSTM actor 0.86 s -> 0.56 s (the LSTM actor's step is the longer
one, so the critic's thread hides less of it). While other jobs hold both cores it gains nothing (0.76 s against
0.75 s), and with the machine oversubscribed (load average 6 on 2 cores) one pair measured 0.81 s -> 1.22 s: a thread
that holds the GIL when the OS preempts it stalls the other.

Checkpoints: :meth:`MAPPOTrainer.state_dict` holds only tensors, dicts, lists, numbers and strings, so
``torch.save`` / ``torch.load(weights_only=True)`` round-trip it. The in-flight rollout (environment state,
recurrent states) is not part of it: after loading, the next rollout starts with
``env.reset(seed=config.seed + iteration)``.

Statistics: ``info`` entries of shape (N,) (e.g. a success flag) are averaged over the episodes that ended during
the rollout and reported as ``episode_<key>``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from hybrid_transport.config.schema import bounded, one_of
from learning.ppo.buffer import Minibatch, RolloutBuffer, shuffled_minibatches
from learning.ppo.env_protocol import (
    FINAL_CRITIC_OBS_KEY,
    EnvOutput,
    MultiAgentVecEnv,
    critic_obs_dim,
    validate_env_output,
)
from learning.ppo.losses import clipped_surrogate_loss, clipped_value_loss, policy_update_diagnostics
from learning.ppo.networks import Actor, Critic
from learning.ppo.returns import compute_gae
from learning.ppo.value_norm import ValueNorm
from learning.runs.validation import ExperimentError, check_fields

_ADVANTAGE_EPS = 1e-8


LR_SCHEDULES = ("constant", "linear", "kl_adaptive")
KL_ADAPT_FACTOR = 1.5  # rsl_rl's step: lr / 1.5 above 2 x target, lr * 1.5 below target / 2


@dataclass(frozen=True)
class PPOSettings:
    """Hyper-parameters of the update: the ``[mappo]`` table of an experiment file (:mod:`learning.runs.experiment`).

    Defaults are the MAPPO reference implementation's (marlbenchmark/on-policy), with no learning-rate schedule,
    no KL guard and no floor on the log-std; the training defaults of this project are
    :data:`learning.runs.experiment.TRAIN_MAPPO`. Ranges are checked on construction (message names the key).
    """

    rollout_length: int = field(default=200, metadata=bounded(1, 100_000))  # steps per env per iteration
    ppo_epochs: int = field(default=15, metadata=bounded(1, 1000))
    num_minibatches: int = field(default=1, metadata=bounded(1, 100_000))
    chunk_length: int = field(default=10, metadata=bounded(1, 10_000))  # BPTT chunk length L of recurrent actors
    actor_lr: float = field(default=5e-4, metadata=bounded(0.0, 1.0, lo_open=True))
    critic_lr: float = field(default=5e-4, metadata=bounded(0.0, 1.0, lo_open=True))
    adam_eps: float = field(default=1e-5, metadata=bounded(0.0, 1.0, lo_open=True))
    clip_eps: float = field(default=0.2, metadata=bounded(0.0, 1.0, lo_open=True))  # ratio clip and value clip
    use_clipped_value_loss: bool = True
    gamma: float = field(default=0.99, metadata=bounded(0.0, 1.0))
    gae_lambda: float = field(default=0.95, metadata=bounded(0.0, 1.0))
    entropy_coef: float = field(default=0.01, metadata=bounded(0.0, 100.0))
    value_loss_coef: float = field(default=1.0, metadata=bounded(0.0, 100.0))
    max_grad_norm: float = field(default=10.0, metadata=bounded(0.0, 1e6, lo_open=True))
    use_huber_loss: bool = True
    huber_delta: float = field(default=10.0, metadata=bounded(0.0, 1e6, lo_open=True))
    use_value_norm: bool = True
    normalize_advantages: bool = True
    team_reward: bool = True  # critic target R_hat = mean over agents (paper); False: each agent's own reward
    #: "constant"; "linear": both rates fall linearly to final_lr_fraction of their value over the stage;
    #: "kl_adaptive": the actor's rate follows the approximate KL (module doc, "Step size")
    lr_schedule: str = field(default="constant", metadata=one_of(*LR_SCHEDULES))
    final_lr_fraction: float = field(default=0.1, metadata=bounded(0.0, 1.0))
    kl_target: float = field(default=0.01, metadata=bounded(0.0, 1.0, lo_open=True))
    min_lr: float = field(default=1e-5, metadata=bounded(0.0, 1.0, lo_open=True))
    max_lr: float = field(default=1e-2, metadata=bounded(0.0, 1.0, lo_open=True))
    #: stop an iteration's epochs once an epoch's mean approximate KL exceeds this; 0: never
    kl_stop: float = field(default=0.0, metadata=bounded(0.0, 10.0))
    #: floor of the actor's log-std, applied after every Adam step (-20: none in practice)
    min_log_std: float = field(default=-20.0, metadata=bounded(-20.0, 2.0))

    def __post_init__(self) -> None:
        check_fields(self, "mappo")
        if self.lr_schedule == "kl_adaptive" and not self.min_lr <= self.actor_lr <= self.max_lr:
            raise ExperimentError(f"experiment key 'mappo.actor_lr' = {self.actor_lr} must lie in "
                                  f"[mappo.min_lr, mappo.max_lr] = [{self.min_lr}, {self.max_lr}] with kl_adaptive")


@dataclass(frozen=True)
class MAPPOConfig(PPOSettings):
    """:class:`PPOSettings` plus what a training stage fixes itself: the seed and stage 3's frozen encoder."""

    #: stage 3: the actor's encoder and its input normalization stay fixed
    freeze_actor_encoder: bool = False
    seed: int = field(default=0, metadata=bounded(0, 2**63 - 1))

    @classmethod
    def from_settings(cls, settings: PPOSettings, *, seed: int, freeze_actor_encoder: bool = False) -> MAPPOConfig:
        values = {f.name: getattr(settings, f.name) for f in dataclasses.fields(PPOSettings)}
        return cls(**values, seed=seed, freeze_actor_encoder=freeze_actor_encoder)


class MAPPOTrainer:
    """Trains a shared ``actor`` and ``critic`` on ``env`` (see the module doc for one iteration)."""

    def __init__(self, env: MultiAgentVecEnv, actor: Actor, critic: Critic, config: MAPPOConfig) -> None:
        if actor.obs_dim != env.obs_dim or actor.act_dim != env.act_dim:
            raise ValueError(f"actor has obs_dim {actor.obs_dim}, act_dim {actor.act_dim}; the environment "
                             f"has {env.obs_dim}, {env.act_dim}")
        if critic.input_dim != critic_obs_dim(env):
            raise ValueError(f"critic input has {critic.input_dim} features, the environment's critic_obs has "
                             f"{critic_obs_dim(env)}")
        self.chunk_length = config.chunk_length if actor.is_recurrent else 1
        if config.rollout_length % self.chunk_length != 0:
            raise ValueError(f"MAPPOConfig.chunk_length {config.chunk_length} must divide rollout_length "
                             f"{config.rollout_length} for a recurrent actor")
        self.env = env
        self.actor = actor
        self.critic = critic
        self.config = config
        if config.freeze_actor_encoder:
            actor.freeze_encoder()
        self.actor_optimizer = torch.optim.Adam(actor.trainable_parameters(), lr=config.actor_lr, eps=config.adam_eps,
                                                foreach=True)
        self.critic_optimizer = torch.optim.Adam(critic.parameters(), lr=config.critic_lr, eps=config.adam_eps,
                                                 foreach=True)
        self.value_norm = ValueNorm() if config.use_value_norm else None
        self.actor_lr = config.actor_lr  # adapted by the KL rule with lr_schedule "kl_adaptive"
        self.actor_lr_factor = 1.0
        self.critic_lr_factor = 1.0
        self.adapt_lr = True
        self.generator = torch.Generator().manual_seed(config.seed)
        self.num_rows = env.num_envs * env.num_agents
        self.buffer = RolloutBuffer(config.rollout_length, self.num_rows, env.obs_dim, env.priv_dim,
                                    critic_obs_dim(env), env.act_dim, actor.state_dim)
        self.iteration = 0
        self.env_steps = 0
        self._output: EnvOutput | None = None
        self._episode_starts = torch.ones(self.num_rows, dtype=torch.bool)
        self._actor_state = actor.initial_state(self.num_rows)
        self._episode_return = np.zeros(env.num_envs)
        self._episode_length = np.zeros(env.num_envs, dtype=np.int64)

    # ----------------------------------------------------------------------------------------------- helpers

    def _rows(self, array: np.ndarray) -> torch.Tensor:
        """(N, A, ...) -> (M, ...) float32 rows."""
        return torch.as_tensor(array, dtype=torch.float32).reshape(self.num_rows, *array.shape[2:])

    def _per_env_to_rows(self, array: np.ndarray) -> torch.Tensor:
        """(N, ...) -> (M, ...) by repeating each environment's entry for its agents."""
        return torch.as_tensor(array).repeat_interleave(self.env.num_agents, dim=0)

    def _denormalized(self, outputs: torch.Tensor) -> torch.Tensor:
        """Critic outputs in return units."""
        return self.value_norm.denormalize(outputs) if self.value_norm is not None else outputs

    def _values(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Critic values in return units."""
        return self._denormalized(self.critic(critic_obs))

    def _start(self) -> EnvOutput:
        output = self.env.reset(seed=self.config.seed + self.iteration)
        validate_env_output(output, self.env, after_step=False)
        self._episode_starts.fill_(True)
        self._actor_state = self.actor.initial_state(self.num_rows)
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        return output

    def set_lr_factors(self, actor: float, critic: float, *, adapt: bool = True) -> None:
        """Scale the next iteration's learning rates (schedule and warm-up of the stage runner); with ``adapt``
        False the KL rule leaves eta alone after it (during a warm-up, whose small steps say nothing about eta)."""
        if not (0.0 <= actor <= 1.0 and 0.0 <= critic <= 1.0):
            raise ValueError(f"learning-rate factors must lie in [0, 1], got {actor}, {critic}")
        self.actor_lr_factor, self.critic_lr_factor, self.adapt_lr = actor, critic, adapt

    def adapt_actor_lr(self, update_kl: float) -> None:
        """The KL rule of the module doc ("Step size"); no-op unless lr_schedule is "kl_adaptive"."""
        config = self.config
        if config.lr_schedule != "kl_adaptive" or not self.adapt_lr:
            return
        if update_kl > 2.0 * config.kl_target:
            self.actor_lr = max(self.actor_lr / KL_ADAPT_FACTOR, config.min_lr)
        elif update_kl < 0.5 * config.kl_target:
            self.actor_lr = min(self.actor_lr * KL_ADAPT_FACTOR, config.max_lr)

    @torch.no_grad()
    def update_kl(self, data: Minibatch) -> tuple[float, float]:
        """(KL, clip fraction) between the rollout's policy and the current one over the whole rollout."""
        return policy_update_diagnostics(self.policy_log_probs(data), data.old_log_probs, self.config.clip_eps)

    # ---------------------------------------------------------------------------------------------- rollout

    @torch.no_grad()
    def collect_rollout(self) -> dict[str, float]:
        """Fill the buffer with T steps, then compute values, advantages and returns; return rollout statistics."""
        env, buf = self.env, self.buffer
        output = self._output if self._output is not None else self._start()
        truncated_steps: list[tuple[int, torch.Tensor, torch.Tensor]] = []
        raw_rewards = np.zeros(self.config.rollout_length)
        finished_returns: list[np.ndarray] = []
        finished_lengths: list[np.ndarray] = []
        finished_info: dict[str, list[np.ndarray]] = {}
        for t in range(self.config.rollout_length):
            obs, priv = self._rows(output.obs), self._rows(output.priv)
            buf.obs[t] = obs
            buf.priv[t] = priv
            buf.critic_obs[t] = self._rows(output.critic_obs)
            buf.episode_starts[t] = self._episode_starts
            buf.actor_states[t] = self._actor_state
            mean, self._actor_state = self.actor(obs[None], priv[None], self._actor_state,
                                                 self._episode_starts[None])
            mean = mean[0]
            actions = mean + torch.exp(self.actor.log_std) * torch.randn(mean.shape, generator=self.generator)
            buf.actions[t] = actions
            buf.log_probs[t] = self.actor.log_prob(actions, mean)

            env_actions = actions.clamp(-1.0, 1.0).reshape(env.num_envs, env.num_agents, env.act_dim).numpy()
            output = env.step(env_actions)
            validate_env_output(output, env, after_step=True)
            assert output.reward is not None and output.done is not None and output.truncated is not None
            reward = output.reward.astype(np.float64)
            raw_rewards[t] = reward.mean()
            if self.config.team_reward:
                reward = np.repeat(reward.mean(axis=1, keepdims=True), env.num_agents, axis=1)
            buf.rewards[t] = self._rows(reward)
            done, truncated = output.done, output.truncated
            buf.terminated[t] = self._per_env_to_rows(done & ~truncated)
            buf.truncated[t] = self._per_env_to_rows(truncated)
            if truncated.any():
                rows = self._per_env_to_rows(truncated).nonzero().flatten()
                final_obs = self._rows(output.info[FINAL_CRITIC_OBS_KEY])[rows]
                truncated_steps.append((t, rows, final_obs))
            self._episode_starts = self._per_env_to_rows(done)

            self._episode_return += output.reward.mean(axis=1)
            self._episode_length += 1
            if done.any():
                finished_returns.append(self._episode_return[done].copy())
                finished_lengths.append(self._episode_length[done].copy())
                for key, value in output.info.items():
                    if isinstance(value, np.ndarray) and value.shape == (env.num_envs,):
                        finished_info.setdefault(key, []).append(value[done].astype(np.float64))
                self._episode_return[done] = 0.0
                self._episode_length[done] = 0
        self._output = output

        steps, rows = self.config.rollout_length, self.num_rows
        buf.value_outputs.copy_(self.critic(buf.critic_obs.reshape(steps * rows, -1)).reshape(steps, rows))
        buf.values.copy_(self._denormalized(buf.value_outputs))
        buf.final_values.zero_()
        if truncated_steps:
            final_values = self._values(torch.cat([obs for _, _, obs in truncated_steps]))
            offset = 0
            for t, truncated_rows, _ in truncated_steps:
                buf.final_values[t, truncated_rows] = final_values[offset : offset + len(truncated_rows)]
                offset += len(truncated_rows)
        last_values = self._values(self._rows(output.critic_obs))
        advantages, returns = compute_gae(buf.rewards, buf.values, last_values, buf.terminated, buf.truncated,
                                          buf.final_values, self.config.gamma, self.config.gae_lambda)
        buf.advantages.copy_(advantages)
        buf.returns.copy_(returns)

        stats = {
            "mean_reward": float(raw_rewards.mean()),
            "episodes": float(sum(len(r) for r in finished_returns)),
            "episode_return_mean": _mean_or_nan(finished_returns),
            "episode_length_mean": _mean_or_nan(finished_lengths),
        }
        for key, values in finished_info.items():
            stats[f"episode_{key}"] = _mean_or_nan(values)
        return stats

    # ----------------------------------------------------------------------------------------------- update

    def policy_log_probs(self, batch: Minibatch) -> torch.Tensor:
        """log pi(a | history) of the batch's actions under the current actor, replayed from the chunk states."""
        mean, _ = self.actor(batch.obs, batch.priv, batch.actor_states, batch.episode_starts)
        return self.actor.log_prob(batch.actions, mean)

    def _actor_step(self, batch: Minibatch) -> dict[str, float]:
        """One Adam step of the actor on the clipped surrogate (minus the entropy bonus) of ``batch``; the log-std
        is clamped to its floor afterwards. Returns the step's losses and diagnostics."""
        config = self.config
        log_probs = self.policy_log_probs(batch)
        approx_kl, clip_fraction = policy_update_diagnostics(log_probs.detach(), batch.old_log_probs, config.clip_eps)
        policy_loss = clipped_surrogate_loss(log_probs, batch.old_log_probs, batch.advantages, config.clip_eps)
        entropy = self.actor.entropy()
        self.actor_optimizer.zero_grad()
        (policy_loss - config.entropy_coef * entropy).backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.actor.trainable_parameters(), config.max_grad_norm)
        self.actor_optimizer.step()
        with torch.no_grad():
            self.actor.log_std.clamp_(min=config.min_log_std)
        return {"policy_loss": policy_loss.item(), "entropy": entropy.item(), "approx_kl": approx_kl,
                "clip_fraction": clip_fraction, "actor_grad_norm": grad_norm.item()}

    def _critic_step(self, batch: Minibatch, value_clip: float | None, huber_delta: float | None) -> dict[str, float]:
        """One Adam step of the critic on the clipped value loss of ``batch`` against normalize(R)."""
        config = self.config
        outputs = self.critic(batch.critic_obs)
        targets = self.value_norm.normalize(batch.returns) if self.value_norm is not None else batch.returns
        value_loss = clipped_value_loss(outputs, batch.old_value_outputs, targets, value_clip, huber_delta)
        self.critic_optimizer.zero_grad()
        (config.value_loss_coef * value_loss).backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.critic.parameters(), config.max_grad_norm)
        self.critic_optimizer.step()
        return {"value_loss": value_loss.item(), "critic_grad_norm": grad_norm.item()}

    def update(self) -> dict[str, float]:
        """PPO epochs over the collected rollout; returns the mean losses and diagnostics over all minibatches."""
        config = self.config
        if self.value_norm is not None:
            self.value_norm.update(self.buffer.returns)
        data = self.buffer.as_chunks(self.chunk_length)
        if config.normalize_advantages:
            advantages = data.advantages
            normalized = (advantages - advantages.mean()) / (advantages.std() + _ADVANTAGE_EPS)
            data = dataclasses.replace(data, advantages=normalized)
        totals = {key: 0.0 for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction",
                                       "actor_grad_norm", "critic_grad_norm")}
        updates = 0
        epochs_run = 0
        value_clip = config.clip_eps if config.use_clipped_value_loss else None
        huber_delta = config.huber_delta if config.use_huber_loss else None
        critic_lr = config.critic_lr * self.critic_lr_factor
        actor_lr = self.actor_lr * self.actor_lr_factor
        for optimizer, lr in ((self.actor_optimizer, actor_lr), (self.critic_optimizer, critic_lr)):
            for group in optimizer.param_groups:
                group["lr"] = lr
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="critic-step") as critic_thread:
            for _ in range(config.ppo_epochs):
                epoch_kl, epoch_updates = 0.0, 0
                for batch in shuffled_minibatches(data, config.num_minibatches, self.generator):
                    critic_step = critic_thread.submit(self._critic_step, batch, value_clip, huber_delta)
                    actor_stats = self._actor_step(batch)
                    step_stats = {**actor_stats, **critic_step.result()}
                    for key, value in step_stats.items():
                        totals[key] += value
                    updates += 1
                    epoch_kl += actor_stats["approx_kl"]
                    epoch_updates += 1
                epochs_run += 1
                if config.kl_stop > 0.0 and epoch_kl / epoch_updates > config.kl_stop:
                    break
        update_kl, update_clip_fraction = self.update_kl(data)
        self.adapt_actor_lr(update_kl)
        self._update_input_norms()
        stats = {key: total / updates for key, total in totals.items()}
        stats.update(actor_lr=actor_lr, critic_lr=critic_lr, ppo_epochs_run=float(epochs_run),
                     update_kl=update_kl, update_clip_fraction=update_clip_fraction,
                     log_std_mean=float(self.actor.log_std.detach().mean()))
        return stats

    @torch.no_grad()
    def _update_input_norms(self) -> None:
        """The rollout's inputs into the running input statistics (module doc, "Input normalization")."""
        buf = self.buffer
        if not self.config.freeze_actor_encoder:
            self.actor.update_input_norm(buf.obs, buf.priv if self.env.priv_dim > 0 else None)
        self.critic.update_input_norm(buf.critic_obs)

    def train_iteration(self) -> dict[str, float]:
        """collect_rollout + update; statistics of both plus timing, iteration and env-step counters."""
        start = time.perf_counter()
        stats = self.collect_rollout()
        collected = time.perf_counter()
        stats.update(self.update())
        finished = time.perf_counter()
        steps = self.env.num_envs * self.config.rollout_length
        self.iteration += 1
        self.env_steps += steps
        stats.update({
            "iteration": float(self.iteration),
            "env_steps": float(self.env_steps),
            "env_steps_per_s": steps / (finished - start),
            "rollout_env_steps_per_s": steps / (collected - start),
            "rollout_time_s": collected - start,
            "update_time_s": finished - collected,
        })
        return stats

    # ---------------------------------------------------------------------------------------------- checkpoint

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimizers, value normalizer, counters, RNG state and config (weights_only-loadable)."""
        state: dict[str, Any] = {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "actor_lr": self.actor_lr,
            "generator": self.generator.get_state(),
            "config": dataclasses.asdict(self.config),
        }
        if self.value_norm is not None:
            state["value_norm"] = self.value_norm.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`; the next rollout restarts the environments."""
        if ("value_norm" in state) != (self.value_norm is not None):
            raise ValueError("checkpoint and trainer disagree on value normalization (use_value_norm)")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        # Deep copies: Optimizer.load_state_dict may keep the given moment tensors, which must not be shared.
        self.actor_optimizer.load_state_dict(copy.deepcopy(state["actor_optimizer"]))
        self.critic_optimizer.load_state_dict(copy.deepcopy(state["critic_optimizer"]))
        if self.value_norm is not None:
            self.value_norm.load_state_dict(state["value_norm"])
        self.iteration = int(state["iteration"])
        self.env_steps = int(state["env_steps"])
        self.actor_lr = float(state.get("actor_lr", self.config.actor_lr))
        self.generator.set_state(state["generator"])
        self._output = None


def _mean_or_nan(chunks: list[np.ndarray]) -> float:
    if not chunks:
        return math.nan
    return float(np.concatenate(chunks).mean())
