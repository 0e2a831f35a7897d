"""Actor/critic networks: shapes, bounds, encoder swap, LSTM resets, orthogonal initialization."""

import math

import pytest
import torch

from learning.ppo.networks import (
    Actor,
    FeedForwardEncoder,
    LSTMEncoder,
    build_actor,
    build_critic,
    diag_gaussian_entropy,
    diag_gaussian_log_prob,
)

OBS, PRIV, ACT, H = 27, 5, 6, 128


def _inputs(length: int, batch: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(length, batch, OBS, generator=g), torch.randn(length, batch, PRIV, generator=g)


def test_actor_and_critic_shapes_and_bounds():
    actor = build_actor(OBS, PRIV, ACT)
    with torch.no_grad():
        actor.mean_layer.weight.mul_(1000.0)  # drive the pre-activation far out: tanh must still bound the mean
    obs, priv = _inputs(3, 8)
    mean, state = actor(obs, priv, actor.initial_state(8), torch.zeros(3, 8, dtype=torch.bool))
    assert mean.shape == (3, 8, ACT) and state.shape == (8, 0)
    assert mean.abs().max().item() <= 1.0 and mean.abs().max().item() > 0.99
    assert actor.encode(obs, priv).shape == (3, 8, H)

    critic = build_critic(OBS, PRIV)
    critic_obs = torch.randn(4, 2, 2 * OBS + PRIV)
    assert critic(critic_obs).shape == (4, 2)
    with pytest.raises(ValueError, match="critic_obs"):
        critic(torch.randn(4, 2 * OBS))


def test_parameter_counts_follow_the_architecture():
    actor = build_actor(OBS, PRIV, ACT)
    expected = ((OBS + PRIV) * H + H) + (OBS * H + H) + (2 * H * H + H) + (H * H + H) + (H * ACT + ACT) + ACT
    assert sum(p.numel() for p in actor.parameters()) == expected
    critic = build_critic(OBS, PRIV)
    expected = ((2 * OBS + PRIV) * H + H) + (OBS * H + H) + (2 * H * H + H) + (H * H + H) + (H + 1)
    assert sum(p.numel() for p in critic.parameters()) == expected


def test_variants_without_privileged_information_ignore_it():
    actor = build_actor(OBS, PRIV, ACT, uses_priv=False)
    obs, priv = _inputs(1, 4)
    starts = torch.zeros(1, 4, dtype=torch.bool)
    m1, _ = actor(obs, priv, actor.initial_state(4), starts)
    m2, _ = actor(obs, priv + 100.0, actor.initial_state(4), starts)
    torch.testing.assert_close(m1, m2)
    critic = build_critic(OBS, PRIV, uses_priv=False)
    x = torch.randn(4, 2 * OBS + PRIV)
    y = x.clone()
    y[:, 2 * OBS:] += 100.0
    torch.testing.assert_close(critic(x), critic(y))
    with_priv = build_critic(OBS, PRIV)
    assert not torch.allclose(with_priv(x), with_priv(y))


def test_encoder_swap_keeps_the_rest_of_the_actor():
    actor = build_actor(OBS, PRIV, ACT)
    before = {name: p.detach().clone() for name, p in actor.named_parameters() if not name.startswith("encoder.")}
    lstm = LSTMEncoder(OBS)
    actor.replace_encoder(lstm)
    assert actor.encoder is lstm and actor.is_recurrent and actor.state_dim == 2 * H
    after = {name: p for name, p in actor.named_parameters() if not name.startswith("encoder.")}
    assert before.keys() == after.keys()
    for name, value in before.items():
        assert torch.equal(value, after[name]), name
    obs, priv = _inputs(5, 3)
    mean, state = actor(obs, priv, actor.initial_state(3), torch.zeros(5, 3, dtype=torch.bool))
    assert mean.shape == (5, 3, ACT) and state.shape == (3, 2 * H)
    with pytest.raises(ValueError, match="encode"):
        actor.encode(obs[0], priv[0])
    with pytest.raises(ValueError, match="features"):
        actor.replace_encoder(FeedForwardEncoder(OBS, 0, out_dim=64))


def test_freeze_encoder_only_freezes_the_encoder():
    actor = build_actor(OBS, PRIV, ACT)
    actor.freeze_encoder()
    frozen = {id(p) for p in actor.encoder.parameters()}
    trainable = actor.trainable_parameters()
    assert frozen and not frozen & {id(p) for p in trainable}
    assert len(trainable) == len(list(actor.parameters())) - len(frozen)


def test_lstm_reset_mask_equals_a_fresh_sequence():
    encoder = LSTMEncoder(OBS)
    obs, _ = _inputs(8, 4, seed=1)
    starts = torch.zeros(8, 4, dtype=torch.bool)
    starts[0] = True
    starts[5, 1] = True  # row 1 starts a new episode at t = 5
    random_state = torch.randn(4, 2 * H)
    g, final = encoder(obs, None, random_state, starts)
    # Row 1 from t = 5 must equal a fresh run on obs[5:, 1] from the zero state.
    fresh_starts = torch.tensor([[True], [False], [False]])
    fresh, fresh_final = encoder(obs[5:, 1:2], None, encoder.initial_state(1), fresh_starts)
    torch.testing.assert_close(g[5:, 1:2], fresh)
    torch.testing.assert_close(final[1:2], fresh_final)
    # Running step by step, carrying the state, reproduces the whole-sequence pass (rows without resets too).
    state = random_state
    for t in range(8):
        g_t, state = encoder(obs[t:t + 1], None, state, starts[t:t + 1])
        torch.testing.assert_close(g_t[0], g[t])
    torch.testing.assert_close(state, final)
    # Without the reset the history of row 1 matters.
    g_no_reset, _ = encoder(obs, None, random_state, torch.zeros(8, 4, dtype=torch.bool) | starts[0:1])
    assert not torch.allclose(g_no_reset[5:, 1], g[5:, 1])


def test_orthogonal_initialization():
    actor = build_actor(OBS, PRIV, ACT)
    eye = torch.eye(H)
    # Hidden layers: gain sqrt(2); rows orthonormal up to the gain (out <= in for all of these).
    for layer in (actor.trunk[0], actor.trunk[2]):
        w = layer.weight.detach()
        torch.testing.assert_close(w @ w.T, 2.0 * eye, atol=1e-5, rtol=0)
        assert torch.count_nonzero(layer.bias) == 0
    w = actor.mean_layer.weight.detach()
    torch.testing.assert_close(w @ w.T, 1e-4 * torch.eye(ACT), atol=1e-9, rtol=0)
    # Input layers have out (128) > in (27): columns are orthonormal instead.
    w = actor.obs_layer.weight.detach()
    torch.testing.assert_close(w.T @ w, 2.0 * torch.eye(OBS), atol=1e-5, rtol=0)
    critic = build_critic(OBS, PRIV)
    w = critic.value_layer.weight.detach()
    assert (w @ w.T).item() == pytest.approx(1.0, abs=1e-6)


def test_gaussian_log_prob_and_entropy_match_torch_distributions():
    mean = torch.randn(10, ACT)
    log_std = torch.linspace(-1.0, 0.5, ACT)
    actions = torch.randn(10, ACT)
    reference = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(diag_gaussian_log_prob(actions, mean, log_std), reference.log_prob(actions).sum(-1))
    torch.testing.assert_close(diag_gaussian_entropy(log_std), reference.entropy()[0].sum())
    assert diag_gaussian_entropy(torch.zeros(1)).item() == pytest.approx(0.5 * math.log(2 * math.pi * math.e))


def test_bad_configurations_raise():
    with pytest.raises(ValueError, match="LSTM"):
        build_actor(OBS, PRIV, ACT, uses_priv=True, recurrent=True)
    with pytest.raises(ValueError, match="obs_dim"):
        Actor(FeedForwardEncoder(OBS, PRIV), 0, ACT)
    encoder = FeedForwardEncoder(OBS, PRIV)
    with pytest.raises(ValueError, match="priv is None"):
        encoder.encode(torch.zeros(2, OBS))


def test_input_normalization_standardizes_before_every_layer():
    torch.manual_seed(0)
    plain = build_actor(OBS, PRIV, ACT)
    torch.manual_seed(0)
    normalized = build_actor(OBS, PRIV, ACT, normalize_inputs=True)
    obs, priv = _inputs(2, 5)
    normalized.update_input_norm(obs * 3.0 + 1.0, priv * 0.1 - 2.0)
    z_obs, z_priv = normalized.normalize(obs, priv)
    starts = torch.zeros(2, 5, dtype=torch.bool)
    with torch.no_grad():
        expected, _ = plain(z_obs, z_priv, plain.initial_state(5), starts)
        got, _ = normalized(obs, priv, normalized.initial_state(5), starts)
    torch.testing.assert_close(got, expected)
    torch.testing.assert_close(normalized.encode(obs, priv), plain.encode(z_obs, z_priv))
    assert {"obs_norm.running_mean", "priv_norm.count"} <= set(normalized.state_dict())
    assert not any("norm" in key for key in plain.state_dict())  # old checkpoints have none and still load


def test_privileged_readout_outputs_teacher_embeddings_of_its_estimate():
    torch.manual_seed(0)
    teacher = FeedForwardEncoder(OBS, PRIV, H)
    from learning.ppo.networks import PrivilegedLSTMEncoder

    encoder = PrivilegedLSTMEncoder.from_teacher(teacher)
    assert not any(p.requires_grad for p in encoder.layer.parameters())
    obs, _ = _inputs(4, 3)
    starts = torch.zeros(4, 3, dtype=torch.bool)
    starts[0] = True
    g, state = encoder(obs, None, encoder.initial_state(3), starts)
    with torch.no_grad():
        p_hat, _ = encoder.history(obs, None, encoder.initial_state(3), starts)
        torch.testing.assert_close(g, teacher.encode(obs, p_hat))
    assert g.shape == (4, 3, H) and state.shape == (3, 2 * H)
