"""Storage of one on-policy rollout and its split into (chunked) minibatches.

Rows: the buffer is agent-agnostic; every (environment k, agent i) pair is one row m = k * A + i, so a rollout of
T steps of N environments with A agents holds tensors of shape (T, M = N * A, ...).

Recurrent state convention: ``actor_states[t]`` is the actor's state *before* step t, and ``episode_starts[t]`` says
that obs[t] is the first observation of an episode, in which case the encoder resets the state before reading it.
Replaying steps t0 .. t0 + L - 1 from ``actor_states[t0]`` with the same starts therefore reproduces the
rollout's forward pass exactly (truncated back-propagation through time over chunks of length L).

Minibatches: the rollout is cut into T / L chunks of L consecutive steps per row (L = 1 for feed-forward actors, so
every sample is its own chunk), chunks are shuffled and split into ``num_minibatches`` groups; each minibatch is
time-major, (L, B, ...), with the state at each chunk start.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch


@dataclass(frozen=True)
class Minibatch:
    """Sequences of L steps for B chunks (time-major); ``actor_states`` is the state at each chunk start."""

    obs: torch.Tensor  # (L, B, obs_dim)
    priv: torch.Tensor  # (L, B, priv_dim)
    critic_obs: torch.Tensor  # (L, B, critic_obs_dim)
    episode_starts: torch.Tensor  # (L, B) bool
    actions: torch.Tensor  # (L, B, act_dim), the unclipped Gaussian samples
    old_log_probs: torch.Tensor  # (L, B)
    old_value_outputs: torch.Tensor  # (L, B), the critic's raw (normalized-space) outputs at collection time
    advantages: torch.Tensor  # (L, B)
    returns: torch.Tensor  # (L, B)
    actor_states: torch.Tensor  # (B, state_dim)

    @property
    def num_chunks(self) -> int:
        return self.actor_states.shape[0]

    def select(self, indices: torch.Tensor) -> Minibatch:
        """The chunks ``indices`` (a 1-D index tensor over B); ``index_select`` gathers the same entries as
        ``tensor[:, indices]`` at a sixth of its cost (measured on the training batch's shapes)."""
        picked = {f.name: getattr(self, f.name).index_select(1, indices)
                  for f in fields(self) if f.name != "actor_states"}
        return Minibatch(**picked, actor_states=self.actor_states.index_select(0, indices))


class RolloutBuffer:
    """Preallocated (T, M, ...) tensors of one rollout; the trainer writes step t in place."""

    def __init__(
        self,
        rollout_length: int,
        num_rows: int,
        obs_dim: int,
        priv_dim: int,
        critic_obs_dim: int,
        act_dim: int,
        state_dim: int,
    ) -> None:
        if rollout_length <= 0 or num_rows <= 0:
            raise ValueError(f"rollout_length and num_rows must be positive, got {rollout_length}, {num_rows}")
        t, m = rollout_length, num_rows
        self.rollout_length = rollout_length
        self.num_rows = num_rows
        self.obs = torch.zeros(t, m, obs_dim)
        self.priv = torch.zeros(t, m, priv_dim)
        self.critic_obs = torch.zeros(t, m, critic_obs_dim)
        self.episode_starts = torch.zeros(t, m, dtype=torch.bool)
        self.actor_states = torch.zeros(t, m, state_dim)
        self.actions = torch.zeros(t, m, act_dim)
        self.log_probs = torch.zeros(t, m)
        self.value_outputs = torch.zeros(t, m)  # raw critic outputs (normalized space when value norm is used)
        self.values = torch.zeros(t, m)  # value estimates V(s_t) in return units (denormalized outputs)
        self.rewards = torch.zeros(t, m)
        self.terminated = torch.zeros(t, m, dtype=torch.bool)
        self.truncated = torch.zeros(t, m, dtype=torch.bool)
        self.final_values = torch.zeros(t, m)
        self.advantages = torch.zeros(t, m)
        self.returns = torch.zeros(t, m)

    def as_chunks(self, chunk_length: int) -> Minibatch:
        """The whole rollout as T / L * M chunks of length L; chunk index = (t0 / L) * M + m."""
        t, m = self.rollout_length, self.num_rows
        if chunk_length <= 0 or t % chunk_length != 0:
            raise ValueError(f"chunk_length must divide the rollout length {t}, got {chunk_length}")
        k = t // chunk_length

        def chunked(tensor: torch.Tensor) -> torch.Tensor:
            rest = tensor.shape[2:]
            return tensor.reshape(k, chunk_length, m, *rest).transpose(0, 1).reshape(chunk_length, k * m, *rest)

        return Minibatch(
            obs=chunked(self.obs),
            priv=chunked(self.priv),
            critic_obs=chunked(self.critic_obs),
            episode_starts=chunked(self.episode_starts),
            actions=chunked(self.actions),
            old_log_probs=chunked(self.log_probs),
            old_value_outputs=chunked(self.value_outputs),
            advantages=chunked(self.advantages),
            returns=chunked(self.returns),
            actor_states=self.actor_states.reshape(k, chunk_length, m, -1)[:, 0].reshape(k * m, -1),
        )


def shuffled_minibatches(
    data: Minibatch, num_minibatches: int, generator: torch.Generator
) -> list[Minibatch]:
    """One epoch: the chunks of ``data`` in a random order, split into ``num_minibatches`` near-equal groups."""
    if not 1 <= num_minibatches <= data.num_chunks:
        raise ValueError(f"num_minibatches must be in [1, {data.num_chunks}] (the number of chunks), "
                         f"got {num_minibatches}")
    order = torch.randperm(data.num_chunks, generator=generator)
    return [data.select(indices) for indices in order.tensor_split(num_minibatches)]
