"""PPO step size: the KL guard, the target-KL stop, the schedule factors, the log-std floor, input normalization."""

import dataclasses

import numpy as np
import pytest
import torch
from test_mappo import TargetEnv

from learning.ppo import mappo
from learning.ppo.input_norm import NORM_CLIP, RunningNorm
from learning.ppo.mappo import KL_ADAPT_FACTOR, MAPPOConfig, MAPPOTrainer
from learning.ppo.networks import build_actor, build_critic
from learning.runs.mappo_stage import StepSchedule

ADAPTIVE = MAPPOConfig(rollout_length=8, ppo_epochs=2, num_minibatches=2, actor_lr=1e-3, lr_schedule="kl_adaptive",
                       kl_target=0.01, min_lr=1e-5, max_lr=1e-2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _trainer(config: MAPPOConfig, *, normalize_inputs: bool = False) -> MAPPOTrainer:
    env = TargetEnv(num_envs=8)
    torch.manual_seed(0)
    actor = build_actor(env.obs_dim, env.priv_dim, env.act_dim, init_log_std=-0.5, normalize_inputs=normalize_inputs)
    critic = build_critic(env.obs_dim, env.priv_dim, normalize_inputs=normalize_inputs)
    return MAPPOTrainer(env, actor, critic, config)


def _with_kl(monkeypatch, kl: float) -> None:
    """Make every minibatch report the approximate KL ``kl`` (the clip fraction is irrelevant here)."""
    monkeypatch.setattr(mappo, "policy_update_diagnostics", lambda *args: (kl, 0.0))


def test_the_kl_guard_lowers_the_step_size_when_kl_is_high(monkeypatch):
    trainer = _trainer(ADAPTIVE)
    _with_kl(monkeypatch, 0.5)  # 50 times the target
    stats = trainer.train_iteration()
    assert stats["actor_lr"] == 1e-3 and stats["update_kl"] == 0.5  # this update ran at the old rate ...
    assert trainer.actor_lr == pytest.approx(1e-3 / KL_ADAPT_FACTOR)  # ... the next runs at a lower one
    stats = trainer.train_iteration()
    assert stats["actor_lr"] == pytest.approx(1e-3 / KL_ADAPT_FACTOR)
    assert trainer.actor_optimizer.param_groups[0]["lr"] == pytest.approx(stats["actor_lr"])
    for _ in range(20):
        trainer.train_iteration()
    assert trainer.actor_lr == pytest.approx(ADAPTIVE.min_lr)  # bounded below


def test_the_kl_guard_raises_the_step_size_when_kl_is_low_and_keeps_it_in_the_band(monkeypatch):
    trainer = _trainer(ADAPTIVE)
    _with_kl(monkeypatch, 0.001)
    trainer.train_iteration()
    assert trainer.actor_lr == pytest.approx(1e-3 * KL_ADAPT_FACTOR)
    _with_kl(monkeypatch, 0.01)  # within [target / 2, 2 target]: unchanged
    before = trainer.actor_lr
    trainer.train_iteration()
    assert trainer.actor_lr == before


def test_the_kl_guard_acts_on_real_updates_and_is_checkpointed():
    """Without a stub: a large step size gives a large KL, which the guard answers by lowering the rate."""
    trainer = _trainer(dataclasses.replace(ADAPTIVE, actor_lr=1e-2, ppo_epochs=4))
    stats = trainer.train_iteration()
    assert stats["update_kl"] > 2 * ADAPTIVE.kl_target
    assert stats["update_kl"] > stats["approx_kl"]  # measured after all steps, it exceeds the pre-step average
    assert trainer.actor_lr == pytest.approx(1e-2 / KL_ADAPT_FACTOR)
    restored = _trainer(ADAPTIVE)
    restored.load_state_dict(trainer.state_dict())
    assert restored.actor_lr == trainer.actor_lr


def test_constant_schedule_leaves_the_rate_alone(monkeypatch):
    trainer = _trainer(dataclasses.replace(ADAPTIVE, lr_schedule="constant"))
    _with_kl(monkeypatch, 0.5)
    trainer.train_iteration()
    assert trainer.actor_lr == 1e-3


def test_target_kl_stop_ends_the_epochs(monkeypatch):
    trainer = _trainer(dataclasses.replace(ADAPTIVE, lr_schedule="constant", ppo_epochs=5, kl_stop=0.02))
    _with_kl(monkeypatch, 0.03)
    assert trainer.train_iteration()["ppo_epochs_run"] == 1
    _with_kl(monkeypatch, 0.01)
    assert trainer.train_iteration()["ppo_epochs_run"] == 5


def test_schedule_and_warm_up_factors():
    linear = StepSchedule("linear", final_lr_fraction=0.1)
    assert linear.factors(0, 10) == (1.0, 1.0)
    assert linear.factors(5, 10) == pytest.approx((0.55, 0.55))
    warm = StepSchedule("constant", final_lr_fraction=0.1, warmup_iterations=3)
    assert [warm.factors(k, 10)[0] for k in range(5)] == pytest.approx([0.25, 0.5, 0.75, 1.0, 1.0])
    assert all(warm.factors(k, 10)[1] == 1.0 for k in range(5))  # the critic trains at full rate
    trainer = _trainer(dataclasses.replace(ADAPTIVE, lr_schedule="constant"))
    trainer.set_lr_factors(0.25, 0.5)
    stats = trainer.train_iteration()
    assert stats["actor_lr"] == pytest.approx(0.25e-3) and stats["critic_lr"] == pytest.approx(0.5 * 5e-4)
    with pytest.raises(ValueError, match="factors"):
        trainer.set_lr_factors(1.5, 1.0)
    assert [warm.adapts(k) for k in range(5)] == [False, False, False, True, True]


def test_the_kl_rule_rests_during_a_warm_up(monkeypatch):
    trainer = _trainer(ADAPTIVE)
    _with_kl(monkeypatch, 0.001)
    trainer.set_lr_factors(0.5, 1.0, adapt=False)
    trainer.train_iteration()
    assert trainer.actor_lr == 1e-3
    trainer.set_lr_factors(1.0, 1.0)
    trainer.train_iteration()
    assert trainer.actor_lr == pytest.approx(1e-3 * KL_ADAPT_FACTOR)


def test_log_std_floor_holds_after_every_step():
    trainer = _trainer(dataclasses.replace(ADAPTIVE, lr_schedule="constant", min_log_std=-0.6, actor_lr=0.05))
    with torch.no_grad():
        trainer.actor.log_std.fill_(-0.6)
    for _ in range(3):
        trainer.train_iteration()
        assert float(trainer.actor.log_std.detach().min()) >= -0.6


def test_input_normalizers_follow_the_rollouts_unless_frozen():
    trainer = _trainer(ADAPTIVE, normalize_inputs=True)
    trainer.train_iteration()
    rows = ADAPTIVE.rollout_length * 8 * 2
    assert trainer.actor.obs_norm.count.item() == rows and trainer.actor.priv_norm.count.item() == rows
    assert trainer.critic.input_norm.count.item() == rows
    frozen = _trainer(dataclasses.replace(ADAPTIVE, freeze_actor_encoder=True), normalize_inputs=True)
    frozen.train_iteration()
    assert frozen.actor.obs_norm.count.item() == 0 and frozen.critic.input_norm.count.item() == rows


def test_running_norm_matches_numpy_and_clips():
    rng = np.random.default_rng(0)
    norm = RunningNorm(3)
    x = torch.zeros(4, 3)
    torch.testing.assert_close(norm(x), x)  # identity before any update
    batches = [rng.normal(loc=[1.0, -2.0, 5.0], scale=[0.1, 3.0, 1.0], size=(n, 3)) for n in (5, 17, 40)]
    for batch in batches:
        norm.update(torch.as_tensor(batch))
    data = np.concatenate(batches)
    np.testing.assert_allclose(norm.running_mean.numpy(), data.mean(0), rtol=1e-10)
    np.testing.assert_allclose(norm.var.numpy(), data.var(0), rtol=1e-10)
    z = norm(torch.as_tensor(data, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    far = norm(torch.tensor([[1e6, 0.0, 0.0]])).numpy()
    assert far[0, 0] == NORM_CLIP
    with pytest.raises(ValueError, match="NaN"):
        norm.update(torch.tensor([[np.nan, 0.0, 0.0]]))
