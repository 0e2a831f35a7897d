"""PPO loss terms as used by MAPPO (paper, Preliminary section).

Policy (clipped surrogate, to be minimized, hence the sign):
    rho = exp(log pi(a|o) - log pi_old(a|o))
    L_actor = -mean( min(rho A, clip(rho, 1 - eps, 1 + eps) A) )
The min takes the clipped term exactly where the clip binds (rho > 1 + eps with A > 0, rho < 1 - eps with A < 0),
and that term is constant in the parameters, so those samples contribute zero gradient.

Value (clipped value loss):
    V_clip = V_old + clip(V - V_old, -eps, eps)
    L_critic = mean( max(l(V - R), l(V_clip - R)) ),   l(e) = e^2 / 2 or Huber_delta(e)
    Huber_delta(e) = e^2 / 2 if |e| <= delta else delta (|e| - delta / 2)
(The paper writes the squared error without the 1/2; the factor only rescales the gradient and matches Huber's
quadratic part, so both options agree for small errors.)

Entropy bonus: the loss adds -entropy_coef * H, i.e. higher entropy is rewarded.
"""

from __future__ import annotations

import torch


def _check_same_shape(**tensors: torch.Tensor) -> None:
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"loss inputs must share one shape, got {shapes}")


def clipped_surrogate_loss(
    log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor, clip_eps: float
) -> torch.Tensor:
    """L_actor = -mean(min(rho A, clip(rho, 1 - eps, 1 + eps) A)) with rho = exp(log_probs - old_log_probs)."""
    if clip_eps <= 0.0:
        raise ValueError(f"clip_eps must be positive, got {clip_eps}")
    _check_same_shape(log_probs=log_probs, old_log_probs=old_log_probs, advantages=advantages)
    ratio = torch.exp(log_probs - old_log_probs)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages
    return -torch.min(unclipped, clipped).mean()


def huber_loss(error: torch.Tensor, delta: float) -> torch.Tensor:
    """Elementwise Huber_delta(e): e^2 / 2 for |e| <= delta, delta (|e| - delta / 2) beyond."""
    if delta <= 0.0:
        raise ValueError(f"huber delta must be positive, got {delta}")
    abs_error = error.abs()
    return torch.where(abs_error <= delta, 0.5 * error.square(), delta * (abs_error - 0.5 * delta))


def clipped_value_loss(
    values: torch.Tensor,
    old_values: torch.Tensor,
    targets: torch.Tensor,
    clip_eps: float | None,
    huber_delta: float | None,
) -> torch.Tensor:
    """L_critic = mean(max(l(V - R), l(V_clip - R))); ``clip_eps=None`` drops the clipped term, ``huber_delta=None``
    uses l(e) = e^2 / 2."""
    _check_same_shape(values=values, old_values=old_values, targets=targets)

    def elementwise(error: torch.Tensor) -> torch.Tensor:
        return 0.5 * error.square() if huber_delta is None else huber_loss(error, huber_delta)

    loss = elementwise(values - targets)
    if clip_eps is not None:
        if clip_eps <= 0.0:
            raise ValueError(f"value clip_eps must be positive, got {clip_eps}")
        clipped_values = old_values + torch.clamp(values - old_values, -clip_eps, clip_eps)
        loss = torch.max(loss, elementwise(clipped_values - targets))
    return loss.mean()


@torch.no_grad()
def policy_update_diagnostics(
    log_probs: torch.Tensor, old_log_probs: torch.Tensor, clip_eps: float
) -> tuple[float, float]:
    """(approx KL, clip fraction): KL(old || new) ~ mean((rho - 1) - log rho) (non-negative, low-variance
    estimator) and the fraction of samples with |rho - 1| > eps."""
    log_ratio = log_probs - old_log_probs
    ratio = torch.exp(log_ratio)
    approx_kl = ((ratio - 1.0) - log_ratio).mean().item()
    clip_fraction = ((ratio - 1.0).abs() > clip_eps).to(torch.float32).mean().item()
    return approx_kl, clip_fraction
