"""Generalized advantage estimation, GAE(gamma, lambda), over a rollout with automatic resets.

For step t of a rollout of length T (any trailing batch shape) with value estimates V_t = V(s_t), the value of
what follows step t within the same episode is

    V'_t = 0                   if the episode terminated at step t (no bootstrap),
    V'_t = V(s_final)          if it was truncated by the time limit (``final_values``: the value of the last
                               observation of the finished episode, which the auto-reset replaced),
    V'_t = V_{t+1}             otherwise, with V_T = ``last_values`` (the state after the rollout).

Then
    delta_t = r_t + gamma V'_t - V_t
    A_t     = delta_t + gamma lambda (1 - end_t) A_{t+1},   A_T = 0,   end_t = terminated_t or truncated_t
    R_t     = A_t + V_t                                     (the lambda-return, the critic's target).
"""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    last_values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    final_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages A and returns R = A + V, both shaped like ``rewards``.

    Args:
        rewards: (T, ...) r_t.
        values: (T, ...) V(s_t).
        last_values: (...) V(s_T), the bootstrap after the last step.
        terminated: (T, ...) bool, episode ended by termination at step t.
        truncated: (T, ...) bool, episode ended by the time limit at step t (exclusive with ``terminated``).
        final_values: (T, ...) V of the last observation of an episode truncated at step t; read only there.
        gamma: discount in [0, 1].
        gae_lambda: GAE lambda in [0, 1].
    """
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    if not 0.0 <= gae_lambda <= 1.0:
        raise ValueError(f"gae_lambda must be in [0, 1], got {gae_lambda}")
    if rewards.dim() < 1:
        raise ValueError("rewards must have a leading time dimension")
    for name, tensor in (("values", values), ("terminated", terminated), ("truncated", truncated),
                         ("final_values", final_values)):
        if tensor.shape != rewards.shape:
            raise ValueError(f"{name} has shape {tuple(tensor.shape)}, expected {tuple(rewards.shape)}")
    if last_values.shape != rewards.shape[1:]:
        raise ValueError(f"last_values has shape {tuple(last_values.shape)}, expected {tuple(rewards.shape[1:])}")
    if terminated.dtype != torch.bool or truncated.dtype != torch.bool:
        raise ValueError("terminated and truncated must be bool tensors")
    if torch.any(terminated & truncated):
        raise ValueError("a step cannot be both terminated and truncated")

    next_values = torch.cat([values[1:], last_values.unsqueeze(0)], dim=0)
    next_values = torch.where(truncated, final_values, next_values)
    next_values = torch.where(terminated, torch.zeros_like(next_values), next_values)
    deltas = rewards + gamma * next_values - values
    continues = (~(terminated | truncated)).to(rewards.dtype)

    advantages = torch.empty_like(rewards)
    running = torch.zeros_like(last_values)
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = deltas[t] + gamma * gae_lambda * continues[t] * running
        advantages[t] = running
    return advantages, advantages + values
