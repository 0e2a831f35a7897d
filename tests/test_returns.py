"""GAE(lambda) against hand-computed cases with a termination and truncations."""

import pytest
import torch

from learning.ppo.returns import compute_gae

GAMMA, LAMBDA = 0.9, 0.5


def _case() -> dict[str, torch.Tensor]:
    # Column 0: terminated at t=1, truncated at t=3 (final value 10).
    # Column 1: truncated at t=1 (final value 5), bootstrapped from last_values = 6 after t=3.
    nan = float("nan")  # final values where no truncation happened must never be read
    return {
        "rewards": torch.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [4.0, 1.0]]),
        "values": torch.tensor([[0.5, 1.0], [1.0, 2.0], [1.5, 3.0], [2.0, 4.0]]),
        "last_values": torch.tensor([100.0, 6.0]),
        "terminated": torch.tensor([[False, False], [True, False], [False, False], [False, False]]),
        "truncated": torch.tensor([[False, False], [False, True], [False, False], [True, False]]),
        "final_values": torch.tensor([[nan, nan], [nan, 5.0], [nan, nan], [10.0, nan]]),
    }


def test_gae_matches_hand_computation():
    advantages, returns = compute_gae(**_case(), gamma=GAMMA, gae_lambda=LAMBDA)
    # Column 0: deltas 1 + .9*1 - .5 = 1.4, 2 + 0 - 1 = 1 (termination), 3 + .9*2 - 1.5 = 3.3, 4 + .9*10 - 2 = 11;
    # A3 = 11, A2 = 3.3 + .45*11 = 8.25, A1 = 1 (episode ended), A0 = 1.4 + .45*1 = 1.85.
    # Column 1: deltas 1 + 1.8 - 1 = 1.8, 1 + 4.5 - 2 = 3.5 (truncation), 1 + 3.6 - 3 = 1.6, 1 + 5.4 - 4 = 2.4;
    # A3 = 2.4, A2 = 1.6 + .45*2.4 = 2.68, A1 = 3.5, A0 = 1.8 + .45*3.5 = 3.375.
    expected_advantages = torch.tensor([[1.85, 3.375], [1.0, 3.5], [8.25, 2.68], [11.0, 2.4]])
    torch.testing.assert_close(advantages, expected_advantages)
    torch.testing.assert_close(returns, expected_advantages + _case()["values"])
    torch.testing.assert_close(returns[:, 0], torch.tensor([2.35, 2.0, 9.75, 13.0]))


def test_lambda_one_gives_discounted_monte_carlo_return_and_lambda_zero_gives_td():
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.3], [0.2], [0.1]])
    no_end = torch.zeros(3, 1, dtype=torch.bool)
    last = torch.tensor([4.0])
    kwargs = dict(rewards=rewards, values=values, last_values=last, terminated=no_end, truncated=no_end,
                  final_values=torch.zeros(3, 1), gamma=GAMMA)
    _, mc_returns = compute_gae(**kwargs, gae_lambda=1.0)
    expected = torch.tensor([[1 + .9 * 2 + .81 * 3 + .729 * 4], [2 + .9 * 3 + .81 * 4], [3 + .9 * 4]])
    torch.testing.assert_close(mc_returns, expected)
    td_advantages, _ = compute_gae(**kwargs, gae_lambda=0.0)
    torch.testing.assert_close(td_advantages, torch.tensor([[1 + .9 * .2 - .3], [2 + .9 * .1 - .2], [3 + .9 * 4 - .1]]))


def test_bad_inputs_raise():
    case = _case()
    both = case["terminated"].clone()
    both[3, 0] = True
    with pytest.raises(ValueError, match="both terminated and truncated"):
        compute_gae(**{**case, "terminated": both}, gamma=GAMMA, gae_lambda=LAMBDA)
    with pytest.raises(ValueError, match="last_values"):
        compute_gae(**{**case, "last_values": torch.zeros(3)}, gamma=GAMMA, gae_lambda=LAMBDA)
    with pytest.raises(ValueError, match="gamma"):
        compute_gae(**case, gamma=1.5, gae_lambda=LAMBDA)


def test_agrees_with_a_forward_sum_over_each_episode():
    """A_t = sum_k (gamma lambda)^k delta_{t+k} up to the end of t's episode (independent, forward computation)."""
    g = torch.Generator().manual_seed(0)
    steps, batch = 12, 5
    rewards, values = torch.randn(steps, batch, generator=g), torch.randn(steps, batch, generator=g)
    last, finals = torch.randn(batch, generator=g), torch.randn(steps, batch, generator=g)
    ends = torch.rand(steps, batch, generator=g)
    terminated, truncated = ends < 0.15, (ends >= 0.15) & (ends < 0.3)
    advantages, _ = compute_gae(rewards, values, last, terminated, truncated, finals, GAMMA, LAMBDA)
    for b in range(batch):
        for t in range(steps):
            total, discount = 0.0, 1.0
            for k in range(t, steps):
                if terminated[k, b]:
                    next_value = 0.0
                elif truncated[k, b]:
                    next_value = finals[k, b].item()
                else:
                    next_value = values[k + 1, b].item() if k + 1 < steps else last[b].item()
                total += discount * (rewards[k, b].item() + GAMMA * next_value - values[k, b].item())
                if terminated[k, b] or truncated[k, b]:
                    break
                discount *= GAMMA * LAMBDA
            assert advantages[t, b].item() == pytest.approx(total, abs=1e-5)
