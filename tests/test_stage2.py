"""Stage 2: the collected data, the encoder fit, and the trivial predictor it is judged against."""

import dataclasses

import pytest
import torch

from hybrid_transport.config.scenario import load_scenario
from hybrid_transport.paths import scenarios_dir
from hybrid_transport.task.env import TransportEnv
from learning.dereco.methods import build_networks, get_method
from learning.dereco.stage2 import (
    EncoderDataset,
    collect_encoder_dataset,
    encoder_loss,
    mean_target_loss,
    student_rollout_losses,
    train_adaptive_encoder,
    trivial_loss,
)
from learning.dereco.stage3 import stage3_actor
from learning.ppo.networks import FeedForwardEncoder, PrivilegedLSTMEncoder
from learning.runs.experiment import Stage2Section

EPISODE_STEPS = 20


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _short_env_and_teacher():
    """Two environments of the train scenario with episodes of EPISODE_STEPS steps, and a fresh teacher."""
    scenario = load_scenario(scenarios_dir() / "train.toml")
    scenario = scenario.replace(task=dataclasses.replace(scenario.task, episode_seconds=EPISODE_STEPS * 0.05))
    env = TransportEnv(scenario, num_envs=2)
    torch.manual_seed(0)
    teacher, _, _ = build_networks(get_method("mappo_w_pi"), env, normalize_inputs=True)
    return env, teacher


def test_collected_episodes_start_fresh_pair_the_robots_and_are_normalized(tmp_path):
    env, teacher = _short_env_and_teacher()
    try:
        teacher.obs_norm.update(torch.randn(50, 27) * 3.0 + 1.0)  # statistics far from the identity
        data = collect_encoder_dataset(env, teacher, episodes=3, seed=5)
    finally:
        env.close()
    assert data.num_sequences == 6 and data.obs.shape == (EPISODE_STEPS, 6, 27)
    assert data.targets.shape == (EPISODE_STEPS, 6, 128) and bool((data.targets >= 0).all())  # ReLU outputs
    assert data.mask.all() and data.episode.tolist() == [0, 0, 1, 1, 2, 2]
    # each robot's sequence records its own row of the environment's p, the same for both robots here
    assert data.priv.shape == (EPISODE_STEPS, 6, env.priv_dim)
    torch.testing.assert_close(data.priv[:, 0::2], data.priv[:, 1::2], rtol=0.0, atol=0.0)
    # Each sequence begins an episode: the previous-action part of the first raw observation is zero, so the
    # recorded (normalized) one equals the normalization of zero.
    zero = teacher.obs_norm(torch.zeros(27))[:6]
    torch.testing.assert_close(data.obs[0, :, :6], zero.expand(6, 6))
    # the targets are the teacher's encoder on the recorded layer inputs
    torch.testing.assert_close(data.targets, teacher.encoder.encode(data.obs, data.priv))


def _object_dataset(episodes: int, length: int, generator: torch.Generator, teacher: FeedForwardEncoder):
    """An object property p (2-D) shows in the first observation only, o_1 = [p, 1], later o_t = noise; the
    target is the teacher's g(o_t, p). The trivial predictor g(o_t, mean p) cannot know p; an LSTM can."""
    p = torch.randn(episodes, 2, generator=generator).repeat_interleave(2, dim=0)  # both robots share it
    obs = torch.randn(length, episodes * 2, 3, generator=generator) * 0.1
    obs[0, :, :2], obs[0, :, 2] = p, 1.0
    priv = p.expand(length, -1, -1).clone()
    with torch.no_grad():
        targets = teacher.encode(obs, priv)
    mask = torch.ones(length, episodes * 2, dtype=torch.bool)
    return EncoderDataset(obs, priv, targets, mask, torch.arange(episodes).repeat_interleave(2))


@pytest.mark.parametrize("readout", ["embedding", "privileged"])
def test_encoder_recovers_the_object_and_reports_both_errors(readout):
    torch.manual_seed(1)
    teacher = FeedForwardEncoder(3, 2, 16)
    with torch.no_grad():
        teacher.layer.weight[:, 3:].mul_(3.0)  # make g depend strongly on p
    data = _object_dataset(episodes=48, length=8, generator=torch.Generator().manual_seed(0), teacher=teacher)
    settings = Stage2Section(epochs=40, batch_size=16, lr=3e-3, validation_fraction=0.25, readout=readout,
                             early_steps=3)
    encoder, report = train_adaptive_encoder(data, teacher, settings, seed=0)
    train_split, validation = data.split(0.25, torch.Generator().manual_seed(0))
    assert not set(validation.episode.tolist()) & set(train_split.episode.tolist())  # whole episodes held out
    assert report["trivial_loss"] == pytest.approx(trivial_loss(teacher, train_split, validation))
    assert report["mean_target_loss"] == pytest.approx(mean_target_loss(train_split, validation))
    assert report["early_trivial_loss"] == pytest.approx(trivial_loss(teacher, train_split,
                                                                      validation.first_steps(3)))
    with torch.no_grad():
        assert float(encoder_loss(encoder, validation)) == pytest.approx(report["validation_loss"], rel=1e-5)
    # the encoder beats the trivial predictor clearly, early steps included
    assert report["validation_loss"] < 0.5 * report["trivial_loss"]
    assert report["early_validation_loss"] < 0.5 * report["early_trivial_loss"]
    if readout == "privileged":  # the stage-1 layer it reads out through stays the teacher's
        torch.testing.assert_close(encoder.layer.layer.weight, teacher.layer.weight)


def test_an_encoder_that_always_answers_the_mean_object_scores_as_the_trivial_predictor_on_student_rollouts():
    """Known answer: a privileged read-out fixed at p_mean (LSTM read-out weights zero, bias p_mean) *is* the
    trivial predictor g(o_t, p_mean), so on the student's own rollouts both errors agree and the ratio is 1."""
    env, teacher = _short_env_and_teacher()
    try:
        encoder = PrivilegedLSTMEncoder.from_teacher(teacher.encoder, hidden_size=16)
        priv_mean = torch.linspace(-0.5, 0.5, teacher.encoder.priv_dim)
        with torch.no_grad():
            encoder.history.readout.weight.zero_()
            encoder.history.readout.bias.copy_(priv_mean)
        report = student_rollout_losses(env, teacher, stage3_actor(teacher, encoder), encoder, priv_mean,
                                        episodes=2, seed=7, early_steps=5)
    finally:
        env.close()
    assert report["trivial_loss"] > 0.0 and report["episodes"] == 2
    assert report["loss"] == pytest.approx(report["trivial_loss"], rel=1e-5)
    assert report["early_loss"] == pytest.approx(report["early_trivial_loss"], rel=1e-5)
    assert report["loss_ratio_to_trivial"] == pytest.approx(1.0, rel=1e-5)
