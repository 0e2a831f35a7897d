"""Running normalization of value targets (the "ValueNorm" of MAPPO).

The critic predicts normalized values; targets are normalized with running statistics of all returns seen,
and predictions are denormalized before they enter GAE:

    normalize(x)   = (x - mu) / sigma,     denormalize(y) = y * sigma + mu,     sigma = sqrt(max(var, min_var)).

Statistics: exact running mean and (population) variance of every value ever fed, merged batch by batch with
Chan et al.'s parallel form of Welford's algorithm (in float64):

    n' = n + m,   delta = mean_b - mu,   mu' = mu + delta m / n',
    M2' = M2 + M2_b + delta^2 n m / n',  var = M2' / n'.

This is a deliberate choice over the on-policy repository's debiased exponential moving average with
beta = 0.99999: that average forgets with a time constant of 1e5 updates, far more than a training run here makes,
so in practice both weigh the whole history; Welford's form does so exactly (and weighs each sample, not each
batch, equally), which makes the statistics testable against numpy. ``min_var`` (1e-2, as in the reference)
floors the variance so that near-constant returns do not blow up the normalized targets.
Before any update mu = 0 and var = 1, i.e. normalization is the identity.
"""

from __future__ import annotations

import torch
from torch import nn


def merge_moments(count: torch.Tensor, running_mean: torch.Tensor, running_m2: torch.Tensor,
                  batch: torch.Tensor) -> None:
    r"""Merge the rows of ``batch`` (dim 0) into a running count, mean and sum of squared deviations, in place
    (Chan et al.'s parallel update): with :math:`n, m` samples and :math:`\delta = \bar x_b - \bar x`,
    :math:`\bar x \leftarrow \bar x + \delta\, m / (n + m)` and
    :math:`M_2 \leftarrow M_2 + M_{2,b} + \delta^2\, n m / (n + m)`."""
    m = float(batch.shape[0])
    batch_mean = batch.mean(dim=0)
    batch_m2 = (batch - batch_mean).square().sum(dim=0)
    n = count.item()
    total = n + m
    delta = batch_mean - running_mean
    running_mean.add_(delta * (m / total))
    running_m2.add_(batch_m2 + delta.square() * (n * m / total))
    count.fill_(total)


class ValueNorm(nn.Module):
    """Running mean/variance normalizer of scalar value targets; state lives in buffers (checkpointable)."""

    running_mean: torch.Tensor
    running_m2: torch.Tensor
    count: torch.Tensor

    def __init__(self, min_var: float = 1e-2) -> None:
        super().__init__()
        if min_var <= 0.0:
            raise ValueError(f"min_var must be positive, got {min_var}")
        self.min_var = min_var
        self.register_buffer("running_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_m2", torch.zeros((), dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @property
    def mean(self) -> torch.Tensor:
        return self.running_mean

    @property
    def var(self) -> torch.Tensor:
        """Population variance of the data fed so far (1 before any update)."""
        if self.count.item() == 0:
            return torch.ones((), dtype=torch.float64)
        return self.running_m2 / self.count

    def _std(self) -> torch.Tensor:
        return torch.sqrt(torch.clamp(self.var, min=self.min_var))

    @torch.no_grad()
    def update(self, values: torch.Tensor) -> None:
        """Merge a batch of values (any shape) into the running statistics."""
        batch = values.detach().to(torch.float64).flatten()
        if batch.numel() == 0:
            raise ValueError("ValueNorm.update got an empty batch")
        if not torch.isfinite(batch).all():
            raise ValueError("ValueNorm.update got NaN or infinite values")
        merge_moments(self.count, self.running_mean, self.running_m2, batch)

    def normalize(self, values: torch.Tensor) -> torch.Tensor:
        return ((values.to(torch.float64) - self.running_mean) / self._std()).to(values.dtype)

    def denormalize(self, values: torch.Tensor) -> torch.Tensor:
        return (values.to(torch.float64) * self._std() + self.running_mean).to(values.dtype)
