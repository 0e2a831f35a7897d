"""PPO losses: the clipped surrogate has zero gradient exactly where the clip binds, the value loss likewise."""

import math

import pytest
import torch

from learning.ppo.losses import clipped_surrogate_loss, clipped_value_loss, huber_loss, policy_update_diagnostics

EPS = 0.2


def _surrogate_grad(ratio: float, advantage: float) -> float:
    log_prob = torch.tensor([math.log(ratio)], requires_grad=True)
    loss = clipped_surrogate_loss(log_prob, torch.zeros(1), torch.tensor([advantage]), EPS)
    loss.backward()
    return log_prob.grad.item()


@pytest.mark.parametrize("ratio, advantage", [(1.5, 1.0), (1.25, 2.0), (0.5, -1.0), (0.75, -3.0)])
def test_gradient_is_zero_where_the_clip_binds(ratio, advantage):
    assert _surrogate_grad(ratio, advantage) == 0.0


@pytest.mark.parametrize("ratio, advantage", [(1.1, 1.0), (0.9, -1.0), (1.0, 2.0),  # inside the band
                                              (0.5, 1.0), (1.5, -1.0)])  # outside, but on the side the min keeps
def test_gradient_is_the_unclipped_one_elsewhere(ratio, advantage):
    # d/dlog pi [-rho A] = -rho A
    assert _surrogate_grad(ratio, advantage) == pytest.approx(-ratio * advantage, rel=1e-6)


def test_surrogate_value_on_a_batch():
    ratios = torch.tensor([1.5, 0.5, 1.1, 0.5])
    advantages = torch.tensor([1.0, -1.0, 2.0, 1.0])
    loss = clipped_surrogate_loss(torch.log(ratios), torch.zeros(4), advantages, EPS)
    # min terms: min(1.5, 1.2) = 1.2; min(-0.5, -0.8) = -0.8; 2.2; min(0.5, 0.8) = 0.5
    assert loss.item() == pytest.approx(-(1.2 - 0.8 + 2.2 + 0.5) / 4, rel=1e-6)


def test_huber_loss_known_values():
    errors = torch.tensor([-3.0, 0.5, 10.0, 12.0, -20.0])
    expected = torch.tensor([4.5, 0.125, 50.0, 10 * (12 - 5.0), 10 * (20 - 5.0)])
    torch.testing.assert_close(huber_loss(errors, 10.0), expected)


def test_clipped_value_loss_and_its_gradient():
    old, value = torch.tensor([0.0]), torch.tensor([1.0], requires_grad=True)
    # Target 2: unclipped 0.5 * 1^2 = 0.5 < clipped 0.5 * (0.2 - 2)^2 = 1.62; the clipped term binds: no gradient.
    loss = clipped_value_loss(value, old, torch.tensor([2.0]), EPS, huber_delta=None)
    assert loss.item() == pytest.approx(1.62)
    loss.backward()
    assert value.grad.item() == 0.0
    # Target 0: unclipped 0.5 > clipped 0.02, gradient of the unclipped term, V - R = 1.
    value.grad = None
    loss = clipped_value_loss(value, old, torch.tensor([0.0]), EPS, huber_delta=None)
    loss.backward()
    assert loss.item() == pytest.approx(0.5) and value.grad.item() == pytest.approx(1.0)
    # Huber with a large error: slope delta; without clipping the unclipped term alone.
    value.grad = None
    loss = clipped_value_loss(value, old, torch.tensor([31.0]), None, huber_delta=10.0)
    loss.backward()
    assert loss.item() == pytest.approx(10 * (30 - 5)) and value.grad.item() == pytest.approx(-10.0)


def test_diagnostics():
    log_probs = torch.log(torch.tensor([1.0, 1.3, 0.7, 1.1]))
    approx_kl, clip_fraction = policy_update_diagnostics(log_probs, torch.zeros(4), EPS)
    ratios = torch.tensor([1.0, 1.3, 0.7, 1.1])
    assert approx_kl == pytest.approx(((ratios - 1) - torch.log(ratios)).mean().item())
    assert clip_fraction == 0.5
    assert policy_update_diagnostics(log_probs, log_probs, EPS) == (0.0, 0.0)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="share one shape"):
        clipped_surrogate_loss(torch.zeros(3), torch.zeros(3), torch.zeros(2), EPS)
    with pytest.raises(ValueError, match="clip_eps"):
        clipped_surrogate_loss(torch.zeros(3), torch.zeros(3), torch.zeros(3), 0.0)
