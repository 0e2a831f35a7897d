"""The DeReCo stages and the resumable training runs, on tiny budgets (2 environments, 1-second episodes)."""

import dataclasses

import numpy as np
import pytest
import torch

from hybrid_transport.env import TransportEnv
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.scenario import load_scenario
from learning.checkpoints import load_checkpoint
from learning.mappo import MAPPOTrainer
from learning.methods import build_networks, get_method
from learning.stages import (
    EncoderDataset,
    TrainSettings,
    collect_encoder_dataset,
    encoder_loss,
    mean_target_loss,
    train,
    train_adaptive_encoder,
)
from learning.training_log import TrainingLog, column, read_log

EPISODE_STEPS = 20
# 1-second episodes are too short for the scripted controller to succeed, so no expert starts here
# (test_expert_starts_train_stage1_only covers them on full-length episodes).
TINY = dict(num_envs=2, rollout_length=10, ppo_epochs=2, num_minibatches=2, stage2_episodes=4, stage2_epochs=3,
            stage2_batch_size=4, expert_start_fraction=0.0, progress=False)
STEPS_PER_ITERATION = 2 * 10


class Killed(Exception):
    """Stands for the process being killed in the middle of an iteration."""


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """As the train command does: on this shared 2-core machine a second torch thread only adds contention."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def tiny_scenario():
    scenario = load_scenario(scenarios_dir() / "train.toml")
    return scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_STEPS * 0.05))


@pytest.fixture(scope="module")
def dereco_run(tiny_scenario, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("dereco")
    settings = TrainSettings(method="dereco", steps=200, stage3_fraction=0.2, **TINY)  # stage 1: 160, stage 3: 40
    return run_dir, train(tiny_scenario, settings, run_dir)


def kill_at(monkeypatch, should_kill):
    """Make MAPPOTrainer.train_iteration raise Killed when should_kill(trainer) holds at its start."""
    original = MAPPOTrainer.train_iteration

    def train_iteration(self):
        if should_kill(self):
            raise Killed
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", train_iteration)


def record_first_iteration(monkeypatch) -> list[int]:
    """Patch train_iteration to record the trainer's iteration counter at every call."""
    seen: list[int] = []
    original = MAPPOTrainer.train_iteration

    def train_iteration(self):
        seen.append(self.iteration)
        return original(self)

    monkeypatch.setattr(MAPPOTrainer, "train_iteration", train_iteration)
    return seen


def test_three_stages_run_end_to_end(dereco_run):
    run_dir, policy_path = dereco_run
    assert policy_path == run_dir / "policy.pt"
    stage1_log, stage3_log = read_log(run_dir / "stage1_log.csv"), read_log(run_dir / "stage3_log.csv")
    assert column(stage1_log, "iteration").tolist() == [1, 2, 3, 4, 5, 6, 7, 8]
    assert column(stage3_log, "iteration").tolist() == [1, 2]
    assert column(read_log(run_dir / "stage2_log.csv"), "epoch").tolist() == [1, 2, 3]
    assert np.isfinite(column(stage1_log, "tracking_reward")).all()

    stage1, stage2, policy = (load_checkpoint(run_dir / name) for name in ("stage1.pt", "stage2.pt", "policy.pt"))
    assert stage1["actor_spec"]["uses_priv"] and not stage1["actor_spec"]["recurrent"]
    assert policy["stage"] == "stage3"
    assert not policy["actor_spec"]["uses_priv"] and policy["actor_spec"]["recurrent"]
    assert "trainer" not in policy  # the shipped policy is lean
    assert stage2["env_steps"] == 4 * EPISODE_STEPS  # 4 complete episodes of 20 steps were collected
    assert policy["total_env_steps"] == 160 + 4 * EPISODE_STEPS + 40
    losses = stage2["losses"]
    assert losses["validation_loss"] <= losses["initial_validation_loss"]  # best epoch kept, never worse than init


def test_stage3_leaves_the_frozen_encoder_bit_identical_while_the_policy_changes(dereco_run):
    run_dir, _ = dereco_run
    stage1, stage2, policy = (load_checkpoint(run_dir / name) for name in ("stage1.pt", "stage2.pt", "policy.pt"))
    actor = policy["actor"]
    for key, value in stage2["encoder"].items():
        assert torch.equal(actor[f"encoder.{key}"], value), key
    shared = [k for k in actor if not k.startswith("encoder.")]
    assert shared and all(k in stage1["actor"] for k in shared)  # trunk, obs layer, mean, log_std: from stage 1
    assert any(not torch.equal(actor[k], stage1["actor"][k]) for k in shared)  # ... and fine-tuned
    # The critic started from stage 1's (same architecture, with PI) and was fine-tuned too.
    latest = load_checkpoint(run_dir / "latest.pt")
    assert latest["stage"] == "stage3"
    critic3, critic1 = latest["trainer"]["critic"], stage1["trainer"]["critic"]
    assert critic3.keys() == critic1.keys()
    assert any(not torch.equal(critic3[k], critic1[k]) for k in critic1)


def test_every_checkpoint_loads_with_weights_only(dereco_run):
    run_dir, _ = dereco_run
    files = sorted(run_dir.glob("*.pt"))
    assert [f.name for f in files] == ["latest.pt", "policy.pt", "stage1.pt", "stage2.pt"]
    for file in files:
        assert isinstance(torch.load(file, weights_only=True), dict)


def test_finished_run_is_not_retrained(dereco_run, tiny_scenario, monkeypatch):
    run_dir, policy_path = dereco_run
    seen = record_first_iteration(monkeypatch)
    settings = TrainSettings(method="dereco", steps=200, stage3_fraction=0.2, **TINY)
    assert train(tiny_scenario, settings, run_dir) == policy_path
    assert seen == []


def test_resume_after_a_kill_continues_from_the_checkpoint(tiny_scenario, tmp_path, monkeypatch):
    settings = TrainSettings(method="mappo_wo_pi", steps=6 * STEPS_PER_ITERATION, checkpoint_every=2, **TINY)
    kill_at(monkeypatch, lambda trainer: trainer.iteration == 3)  # killed during iteration 4
    with pytest.raises(Killed):
        train(tiny_scenario, settings, tmp_path)
    # Iterations 1-3 were logged, the last checkpoint is from iteration 2.
    assert column(read_log(tmp_path / "mappo_log.csv"), "iteration").tolist() == [1, 2, 3]
    checkpoint = load_checkpoint(tmp_path / "latest.pt")
    assert checkpoint["iteration"] == 2
    monkeypatch.undo()

    seen = record_first_iteration(monkeypatch)
    policy = load_checkpoint(train(tiny_scenario, settings, tmp_path))
    assert seen == [2, 3, 4, 5]  # continued from the checkpoint, not from scratch
    log = read_log(tmp_path / "mappo_log.csv")
    assert column(log, "iteration").tolist() == [1, 2, 3, 4, 5, 6]  # iteration 3 once, from the resumed run
    assert column(log, "env_steps").tolist() == [STEPS_PER_ITERATION * i for i in range(1, 7)]
    assert policy["env_steps"] == 6 * STEPS_PER_ITERATION


def test_dereco_resumes_from_the_last_finished_stage(tiny_scenario, tmp_path, monkeypatch):
    settings = TrainSettings(method="dereco", steps=5 * STEPS_PER_ITERATION, stage3_fraction=0.4, **TINY)
    kill_at(monkeypatch, lambda trainer: trainer.config.freeze_actor_encoder and trainer.iteration == 1)
    with pytest.raises(Killed):
        train(tiny_scenario, settings, tmp_path)
    stage1_bytes = (tmp_path / "stage1.pt").read_bytes()
    stage2_bytes = (tmp_path / "stage2.pt").read_bytes()
    assert load_checkpoint(tmp_path / "latest.pt")["stage"] == "stage3"
    monkeypatch.undo()

    seen = record_first_iteration(monkeypatch)
    train(tiny_scenario, settings, tmp_path)
    assert seen == [1]  # only stage 3's second iteration ran again
    assert (tmp_path / "stage1.pt").read_bytes() == stage1_bytes
    assert (tmp_path / "stage2.pt").read_bytes() == stage2_bytes
    assert column(read_log(tmp_path / "stage3_log.csv"), "iteration").tolist() == [1, 2]


def test_log_resume_drops_later_rows_and_a_row_torn_by_a_kill(tmp_path):
    log = TrainingLog(tmp_path / "log.csv", ("iteration", "loss"), key="iteration")
    log.open(resume_after=0)
    for iteration in (1, 2, 3):
        log.append({"iteration": iteration, "loss": 0.5})
    with open(tmp_path / "log.csv", "a") as stream:
        stream.write("1")  # the first characters of row 12, where the kill struck
    log.open(resume_after=2)
    assert [row["iteration"] for row in read_log(tmp_path / "log.csv")] == ["1", "2"]
    log.open(resume_after=0)
    assert read_log(tmp_path / "log.csv") == []


def test_a_resumed_run_must_use_the_same_settings(tiny_scenario, tmp_path):
    train(tiny_scenario, TrainSettings(method="mappo_w_pi", steps=STEPS_PER_ITERATION, **TINY), tmp_path)
    with pytest.raises(ValueError, match="seed"):
        train(tiny_scenario, TrainSettings(method="mappo_w_pi", steps=STEPS_PER_ITERATION, seed=1, **TINY), tmp_path)


def test_settings_refuse_bad_values():
    with pytest.raises(ValueError, match="unknown method"):
        TrainSettings(method="ppo", steps=10)
    with pytest.raises(ValueError, match="stage3_fraction"):
        TrainSettings(method="dereco", steps=10, stage3_fraction=1.0)
    with pytest.raises(ValueError, match="steps"):
        TrainSettings(method="dereco", steps=0)
    assert TrainSettings(method="dereco", steps=1000, stage3_fraction=0.25).stage_steps() == (750, 250)


def test_collected_episodes_start_fresh_and_pair_the_robots(tiny_scenario):
    env = TransportEnv(tiny_scenario, num_envs=2)
    try:
        torch.manual_seed(0)
        teacher, _, _ = build_networks(get_method("mappo_w_pi"), env)
        data = collect_encoder_dataset(env, teacher, episodes=3, seed=5)
    finally:
        env.close()
    assert data.num_sequences == 6 and data.obs.shape == (EPISODE_STEPS, 6, 27)
    assert data.targets.shape == (EPISODE_STEPS, 6, 128) and bool((data.targets >= 0).all())  # ReLU outputs
    assert data.mask.all()
    assert data.episode.tolist() == [0, 0, 1, 1, 2, 2]
    # Each sequence begins an episode: the previous-action part of the first observation is zero.
    assert torch.equal(data.obs[0, :, :6], torch.zeros(6, 6))
    assert data.obs[1:, :, :6].abs().sum() > 0


def _memory_dataset(episodes: int, length: int, generator: torch.Generator) -> EncoderDataset:
    """Targets that need memory: g_t = [x_1, x_t], x the observation's first feature (x_1 seen only at t = 1)."""
    obs = torch.randn(length, episodes * 2, 3, generator=generator)
    x = obs[..., 0]
    targets = torch.stack([x[:1].expand(length, -1), x], dim=-1)
    mask = torch.ones(length, episodes * 2, dtype=torch.bool)
    return EncoderDataset(obs, targets, mask, torch.arange(episodes).repeat_interleave(2))


def test_adaptive_encoder_learns_history_targets_and_reports_held_out_loss():
    data = _memory_dataset(episodes=32, length=8, generator=torch.Generator().manual_seed(0))
    encoder, losses = train_adaptive_encoder(data, epochs=30, batch_size=16, lr=3e-3, validation_fraction=0.25,
                                             seed=0)
    train_split, validation = data.split(0.25, torch.Generator().manual_seed(0))
    assert validation.num_sequences == 16 and train_split.num_sequences == 48
    assert not set(validation.episode.tolist()) & set(train_split.episode.tolist())  # whole episodes held out
    assert losses["mean_target_loss"] == pytest.approx(mean_target_loss(train_split, validation))
    # Forgetting x_1 alone would cost half the baseline (var x_1 = 1 of the 2 features' total); the LSTM keeps it.
    assert losses["validation_loss"] < 0.25 * losses["mean_target_loss"]
    with torch.no_grad():
        assert float(encoder_loss(encoder, validation)) == pytest.approx(losses["validation_loss"], rel=1e-5)


def test_expert_starts_train_stage1_only(tmp_path):
    """Stage 1 trains from expert start states (its seeds are recorded); stages 2 and 3 start every episode at home."""
    from learning.stages import expert_start_seed_range

    scenario = load_scenario(scenarios_dir() / "train.toml")  # full-length episodes: the scripted run must succeed
    settings = TrainSettings(method="dereco", steps=2 * STEPS_PER_ITERATION, stage3_fraction=0.5,
                             expert_start_episodes=2, init_log_std=-1.0,
                             **{**TINY, "stage2_episodes": 2, "expert_start_fraction": 1.0})
    train(scenario, settings, tmp_path)
    stage1 = load_checkpoint(tmp_path / "stage1.pt")
    assert list(expert_start_seed_range(settings)) in stage1["training_seed_ranges"]
    assert torch.allclose(stage1["actor"]["log_std"], torch.full((6,), -1.0), atol=0.01)  # 4 Adam steps: near -1
    stage2 = load_checkpoint(tmp_path / "stage2.pt")
    assert stage2["env_steps"] == 2 * scenario.episode_steps  # whole episodes from the initial state
