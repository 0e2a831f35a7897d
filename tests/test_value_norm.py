"""Running value normalization: statistics equal numpy's over all data fed; normalize and denormalize invert."""

import io

import numpy as np
import pytest
import torch

from learning.ppo.value_norm import ValueNorm


def test_statistics_match_numpy_over_batches_of_different_sizes():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=n) for n in (7, 100, 1, 33)] + [rng.normal(-5.0, 0.5, size=(4, 5))]
    norm = ValueNorm()
    for batch in batches:
        norm.update(torch.as_tensor(batch, dtype=torch.float32))
    data = np.concatenate([b.astype(np.float32).astype(np.float64).ravel() for b in batches])
    assert norm.count.item() == data.size
    np.testing.assert_allclose(norm.mean.item(), data.mean(), rtol=1e-12)
    np.testing.assert_allclose(norm.var.item(), data.var(), rtol=1e-12)


def test_normalize_uses_the_statistics_and_denormalize_inverts_it():
    norm = ValueNorm()
    x = torch.tensor([1.0, 2.0, 3.0, 10.0])
    torch.testing.assert_close(norm.normalize(x), x)  # identity before any update
    norm.update(x)
    mean, std = x.double().mean().item(), x.double().std(unbiased=False).item()
    torch.testing.assert_close(norm.normalize(x), ((x.double() - mean) / std).float())
    y = torch.linspace(-50.0, 50.0, 11)
    torch.testing.assert_close(norm.denormalize(norm.normalize(y)), y)
    torch.testing.assert_close(norm.normalize(norm.denormalize(y)), y)


def test_variance_floor_keeps_constant_returns_finite():
    norm = ValueNorm(min_var=1e-2)
    norm.update(torch.full((10,), 4.0))
    assert norm.var.item() == 0.0
    torch.testing.assert_close(norm.normalize(torch.tensor([4.1])), torch.tensor([1.0]))


def test_state_survives_weights_only_checkpoint():
    norm = ValueNorm()
    norm.update(torch.tensor([1.0, 5.0, 9.0]))
    buffer = io.BytesIO()
    torch.save(norm.state_dict(), buffer)
    buffer.seek(0)
    restored = ValueNorm()
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    assert restored.mean.item() == norm.mean.item() and restored.var.item() == norm.var.item()


def test_bad_input_raises():
    with pytest.raises(ValueError, match="NaN"):
        ValueNorm().update(torch.tensor([1.0, float("nan")]))
    with pytest.raises(ValueError, match="empty"):
        ValueNorm().update(torch.tensor([]))
