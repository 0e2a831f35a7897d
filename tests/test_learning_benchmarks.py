"""The learning benchmarks run and report what they promise (tiny budgets; their figures are not checked here)."""

import argparse

import pytest

from hybrid_transport.paths import data_root
from learning.benchmarks import encoder, step_size, train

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
    result = encoder.run(_args(encoder, "--num-envs", "2", "--trials", "4", "--epochs", "1"))
    for readout in ("embedding", "privileged"):
        assert {"validation_loss", "trivial_loss", "early_validation_loss", "early_trivial_loss",
                "loss_ratio_to_trivial"} <= set(result[readout])
    assert result["embedding"]["trivial_loss"] == result["privileged"]["trivial_loss"]  # the same split


def test_train_bench_splits_the_iteration_into_parts_that_sum_to_it():
    result = train.run(_args(train, "--num-envs", "2", "--iterations", "1", "--no-reference",
                             "--expert-start-episodes", "2"))
    split, shares = result["split_s_per_iteration"], result["split_shares"]
    assert list(split) == list(train.SPLIT) and all(value > 0.0 for value in split.values()), split
    assert sum(split.values()) == pytest.approx(result["iteration_s"])
    assert sum(shares.values()) == pytest.approx(1.0)
    assert result["settings"] == {"rollout_length": 100, "ppo_epochs": 5, "num_minibatches": 4}  # dereco.toml's
    assert result["update_actor_steps_s"] > 0.0 and result["update_critic_steps_s"] > 0.0
    assert set(result["calibration"]) == {"raw_rollout_steps_per_s", "reference_qp_solve_us"}
    # dereco.toml's expert starts: half of the episodes start along the oracle's recorded episodes
    assert result["expert_starts"]["fraction"] == 0.5 and result["expert_starts"]["snapshots"] > 0
    # the default actor is Table I's trained seed-0 policy of the method, so that the states are a run's
    assert result["actor_from"].endswith("checkpoints/table1/mappo_w_pi_seed0/policy.pt")
    with pytest.raises(SystemExit):  # the option's range, refused by the parser
        _args(train, "--expert-start-episodes", "-1")


def test_train_bench_refuses_an_actor_it_cannot_load():
    table1 = data_root() / "checkpoints" / "table1"
    with pytest.raises(ValueError, match="is a 'mappo_w_pi' policy, the benchmark trains 'mappo_wo_ae'"):
        train.run(_args(train, "--method", "mappo_wo_ae", "--actor-from", str(table1 / "mappo_w_pi_seed0")))
    with pytest.raises(ValueError, match="no policy checkpoint at"):
        train.run(_args(train, "--actor-from", str(table1 / "no_such_policy.pt")))
