"""The learning benchmarks run and report what they promise (tiny budgets; their figures are not checked here)."""

import argparse

import pytest

from learning.benchmarks import encoder, step_size

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _args(module, *argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(list(argv))


def test_step_size_bench_compares_rules_from_the_shipped_teacher():
    result = step_size.run(_args(step_size, "--num-envs", "2", "--iterations", "2", "--rules", "constant,kl_adaptive"))
    assert result["constant"]["actor_lr"] == [5e-4, 5e-4]
    assert len(result["kl_adaptive"]["actor_lr"]) == 2 and result["kl_adaptive"]["update_kl_median"] > 0.0
    with pytest.raises(ValueError, match="rules"):
        step_size.run(_args(step_size, "--rules", "adam"))


def test_encoder_bench_reports_both_read_outs_against_the_trivial_predictor():
    result = encoder.run(_args(encoder, "--num-envs", "2", "--episodes", "4", "--epochs", "1"))
    for readout in ("embedding", "privileged"):
        assert {"validation_loss", "trivial_loss", "early_validation_loss", "early_trivial_loss",
                "loss_ratio_to_trivial"} <= set(result[readout])
    assert result["embedding"]["trivial_loss"] == result["privileged"]["trivial_loss"]  # the same split
