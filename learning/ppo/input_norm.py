"""Running normalization of network inputs (observations, privileged information, critic inputs).

Each feature k is standardized with the running mean and variance of every row fed so far, and clipped:

    normalize(x)_k = clip((x_k - mu_k) / sqrt(var_k + eps), -clip, clip),    eps = 1e-6, clip = 5.

Why: the observation mixes radians, metres, {0, 1} gripper states and {-1, 0, +1} force signals, and the
privileged information's mass (0.2 to 1.0 kg) and friction (0.5 to 1.0) barely move while the one-hot flips
between 0 and 1; unnormalized, the continuous privileged values hardly reach the first layer. Standardizing
makes every feature's spread one (as rsl_rl's ``EmpiricalNormalization`` does; the clip guards against a
feature that was constant so far and then moves).

Statistics are merged batch by batch with Chan et al.'s parallel Welford update (float64), as
:class:`learning.ppo.value_norm.ValueNorm` does for the value targets:

    n' = n + m,   delta = mean_b - mu,   mu' = mu + delta m / n',   M2' = M2 + M2_b + delta^2 n m / n'.

Before the first update the normalizer is the identity (mu = 0, var = 1). The trainer updates it once per
iteration *after* the PPO epochs, from that iteration's rollout, so that the log-probabilities of the update
are computed with the normalization the rollout was collected with. Its state lives in buffers, so it is part
of the network's ``state_dict`` and travels with every checkpoint (``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import torch
from torch import nn

from learning.ppo.value_norm import merge_moments

NORM_EPS = 1e-6
NORM_CLIP = 5.0


class RunningNorm(nn.Module):
    """Per-feature running standardization of inputs of shape (..., dim) (module doc)."""

    running_mean: torch.Tensor
    running_m2: torch.Tensor
    count: torch.Tensor

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim <= 0:
            raise ValueError(f"dim must be positive, got {dim}")
        self.dim = dim
        self.register_buffer("running_mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("running_m2", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @property
    def var(self) -> torch.Tensor:
        """Population variance per feature (1 before any update)."""
        if self.count.item() == 0:
            return torch.ones(self.dim, dtype=torch.float64)
        return self.running_m2 / self.count

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the rows of ``x`` (..., dim) into the statistics; non-finite rows are refused."""
        batch = x.detach().to(torch.float64).reshape(-1, self.dim)
        if batch.shape[0] == 0:
            raise ValueError("RunningNorm.update got an empty batch")
        if not torch.isfinite(batch).all():
            raise ValueError("RunningNorm.update got NaN or infinite values")
        merge_moments(self.count, self.running_mean, self.running_m2, batch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.dim:
            raise ValueError(f"input has last dimension {x.shape[-1]}, the normalizer {self.dim}")
        scale = torch.sqrt(self.var + NORM_EPS)
        return ((x - self.running_mean.to(x.dtype)) / scale.to(x.dtype)).clamp(-NORM_CLIP, NORM_CLIP)
