"""MAPPO trainer on toy cooperative environments that follow the learning.ppo.env_protocol API."""

import dataclasses
import io
from pathlib import Path

import numpy as np
import pytest
import torch

from learning.ppo.env_protocol import EnvOutput, MultiAgentVecEnv
from learning.ppo.mappo import MAPPOConfig, MAPPOTrainer
from learning.ppo.networks import LSTMEncoder, PrivilegedLSTMEncoder, build_actor, build_critic

TARGET_HALF_RANGE = 0.6
TARGET_VARIANCE = 2 * (2 * TARGET_HALF_RANGE) ** 2 / 12  # summed over the two action dimensions: 0.24


class TargetEnv:
    """Both agents are rewarded jointly, r = -(|a_1 - x|^2 + |a_2 - x|^2) / 2, for acting close to a target x
    that is known only through the privileged information p = x (observations are noise). Episodes are truncated
    after ``horizon`` steps and terminate when both agents are within ``tolerance`` of the target."""

    obs_dim, priv_dim, act_dim, num_agents = 3, 2, 2, 2

    def __init__(self, num_envs: int = 32, horizon: int = 8, tolerance: float = 0.05) -> None:
        self.num_envs, self.horizon, self.tolerance = num_envs, horizon, tolerance
        self.rng = np.random.default_rng(0)
        self.target = np.zeros((num_envs, 2))
        self.t = np.zeros(num_envs, dtype=np.int64)

    def _new_targets(self, envs: np.ndarray) -> None:
        self.target[envs] = self.rng.uniform(-TARGET_HALF_RANGE, TARGET_HALF_RANGE, size=(len(envs), 2))
        self.t[envs] = 0

    def _obs(self) -> np.ndarray:
        return self.rng.normal(size=(self.num_envs, 2, self.obs_dim)).astype(np.float32)

    def _priv(self) -> np.ndarray:
        """p_i = x for both agents, (N, A, priv_dim)."""
        return np.repeat(self.target.astype(np.float32)[:, None], 2, axis=1)

    def _critic_obs(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, obs[:, ::-1], self._priv()], axis=-1)

    def _output(self, obs: np.ndarray, **step_fields) -> EnvOutput:
        return EnvOutput(obs=obs, priv=self._priv(), critic_obs=self._critic_obs(obs), **step_fields)

    def reset(self, seed: int | None = None) -> EnvOutput:
        self.rng = np.random.default_rng(seed)
        self._new_targets(np.arange(self.num_envs))
        return self._output(self._obs())

    def _errors(self, actions: np.ndarray) -> np.ndarray:
        assert actions.shape == (self.num_envs, 2, self.act_dim) and np.abs(actions).max() <= 1.0
        return ((actions - self.target[:, None]) ** 2).sum(-1)

    def step(self, actions: np.ndarray) -> EnvOutput:
        errors = self._errors(actions)
        reward = np.repeat(-errors.mean(1, keepdims=True), 2, axis=1).astype(np.float32)
        self.t += 1
        terminated = (errors < self.tolerance ** 2).all(1)
        truncated = (self.t >= self.horizon) & ~terminated
        done = terminated | truncated
        obs = self._obs()
        final_critic_obs = self._critic_obs(obs)  # the next observation of the finished episode
        self._new_targets(np.flatnonzero(done))
        return self._output(obs, reward=reward, done=done, truncated=truncated,
                            info={"final_critic_obs": final_critic_obs, "error": errors.mean(1)})


class MemoryEnv(TargetEnv):
    """The target is shown in the observation, o = [1, x], only at an episode's first step (o = 0 afterwards);
    only a policy with memory can act well later. p = x for the critic. Every episode is truncated."""

    def _obs(self) -> np.ndarray:
        first = (self.t == 0).astype(np.float32)[:, None]
        cue = np.concatenate([first, self.target * first], axis=-1).astype(np.float32)
        return np.repeat(cue[:, None], 2, axis=1)

    def step(self, actions: np.ndarray) -> EnvOutput:
        errors = self._errors(actions)
        reward = np.repeat(-errors.mean(1, keepdims=True), 2, axis=1).astype(np.float32)
        self.t += 1
        truncated = self.t >= self.horizon
        final_critic_obs = self._critic_obs(self._obs())
        self._new_targets(np.flatnonzero(truncated))
        return self._output(self._obs(), reward=reward, done=truncated.copy(), truncated=truncated,
                            info={"final_critic_obs": final_critic_obs, "error": errors.mean(1)})


class RecordingEnv:
    """Passes everything through and keeps every output."""

    def __init__(self, env: TargetEnv) -> None:
        self.env, self.outputs = env, []
        for name in ("obs_dim", "priv_dim", "act_dim", "num_envs", "num_agents"):
            setattr(self, name, getattr(env, name))

    def reset(self, seed=None):
        self.outputs.append(self.env.reset(seed))
        return self.outputs[-1]

    def step(self, actions):
        self.outputs.append(self.env.step(actions))
        return self.outputs[-1]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


FAST = MAPPOConfig(rollout_length=16, ppo_epochs=5, num_minibatches=4, actor_lr=2e-3)


def _trainer(env, config: MAPPOConfig, recurrent: bool = False, uses_priv: bool = True, init_seed: int = 0):
    torch.manual_seed(init_seed)
    actor = build_actor(env.obs_dim, env.priv_dim, env.act_dim, uses_priv=uses_priv and not recurrent,
                        recurrent=recurrent, init_log_std=-0.5)
    return MAPPOTrainer(env, actor, build_critic(env.obs_dim, env.priv_dim), config)


def test_toy_envs_follow_the_protocol():
    assert isinstance(TargetEnv(), MultiAgentVecEnv) and isinstance(MemoryEnv(), MultiAgentVecEnv)


def test_reference_defaults():
    c = MAPPOConfig()
    assert (c.actor_lr, c.critic_lr, c.clip_eps, c.gae_lambda, c.gamma, c.entropy_coef, c.max_grad_norm) == \
        (5e-4, 5e-4, 0.2, 0.95, 0.99, 0.01, 10.0)
    assert c.use_huber_loss and c.huber_delta == 10.0 and c.use_value_norm and c.use_clipped_value_loss
    assert (c.ppo_epochs, c.num_minibatches, c.rollout_length, c.chunk_length) == (15, 1, 200, 10)


def test_trainer_learns_to_use_the_privileged_target():
    env = TargetEnv(num_envs=32)
    trainer = _trainer(env, FAST)
    history = [trainer.train_iteration() for _ in range(20)]
    first, last = history[0], history[-1]
    assert last["mean_reward"] > first["mean_reward"] + 0.3, (first["mean_reward"], last["mean_reward"])
    for key in ("value_loss", "policy_loss", "entropy", "approx_kl", "clip_fraction", "env_steps_per_s",
                "episode_return_mean", "episode_error"):
        assert np.isfinite(last[key]), key
    assert last["env_steps"] == 20 * 32 * 16 and last["entropy"] < first["entropy"]
    # The deterministic policy tracks the target, which it can only know from p: its error is far below the best
    # target-independent action's (the target variance).
    out = env.reset(seed=123)
    with torch.no_grad():
        obs = torch.as_tensor(out.obs).reshape(-1, env.obs_dim)
        priv = torch.as_tensor(out.priv).reshape(-1, env.priv_dim)
        mean, _ = trainer.actor(obs[None], priv[None], trainer.actor.initial_state(64),
                                torch.ones(1, 64, dtype=torch.bool))
    error = ((mean[0].numpy() - np.repeat(env.target, 2, axis=0)) ** 2).sum(-1).mean()
    assert error < 0.3 * TARGET_VARIANCE, error


def test_recurrent_trainer_learns_to_remember_the_cue():
    env = MemoryEnv(num_envs=32, horizon=5)
    config = dataclasses.replace(FAST, rollout_length=20, chunk_length=10)
    trainer = _trainer(env, config, recurrent=True)
    history = [trainer.train_iteration() for _ in range(25)]
    # A memoryless policy sees o = 0 on 4 of 5 steps, so its expected reward is at most -0.8 * 0.24 = -0.192.
    memoryless_bound = -0.8 * TARGET_VARIANCE
    assert history[0]["mean_reward"] < memoryless_bound
    assert history[-1]["mean_reward"] > memoryless_bound + 0.04, history[-1]["mean_reward"]


def test_rollout_resets_recurrent_state_at_episode_starts_and_replays_exactly():
    env = RecordingEnv(MemoryEnv(num_envs=4, horizon=3))
    config = MAPPOConfig(rollout_length=12, chunk_length=4, ppo_epochs=1)  # chunks straddle episode ends
    trainer = _trainer(env, config, recurrent=True)
    with torch.no_grad():  # a state-sensitive mean (the 0.01 output gain makes log-probs nearly state-blind)
        torch.nn.init.orthogonal_(trainer.actor.mean_layer.weight, gain=3.0)
    trainer.collect_rollout()
    trainer.collect_rollout()  # the second rollout starts mid-stream, with carried states
    buf, actor = trainer.buffer, trainer.actor
    truncated_rows = torch.stack([torch.as_tensor(o.truncated).repeat_interleave(2) for o in env.outputs[-12:]])
    # starts[t + 1] = episode ended at t; with horizon 3 and 12 steps an episode starts every third step
    torch.testing.assert_close(buf.episode_starts[1:], truncated_rows[:-1])
    assert buf.episode_starts[::3].all() and not buf.episode_starts[1::3].any()
    # The state stored before an episode start is the previous episode's (nonzero): the mask does the reset ...
    assert buf.actor_states[3].abs().sum() > 0
    # ... so replaying from a zero state at every episode start reproduces the rollout's log-probabilities,
    with torch.no_grad():
        for t in (3, 6, 9):
            mean, _ = actor(buf.obs[t:t + 1], buf.priv[t:t + 1], actor.initial_state(8),
                            torch.zeros(1, 8, dtype=torch.bool))
            torch.testing.assert_close(actor.log_prob(buf.actions[t], mean[0]), buf.log_probs[t])
        # and so does the chunked replay used by the update (stored chunk-start states + masks),
        data = buf.as_chunks(trainer.chunk_length)
        replay = trainer.policy_log_probs(data)
        torch.testing.assert_close(replay, data.old_log_probs, atol=1e-5, rtol=1e-5)
        # (the critic, too, starts the update exactly at the centre of its clip window)
        torch.testing.assert_close(trainer.critic(data.critic_obs), data.old_value_outputs)
        # while ignoring the masks gives different log-probabilities.
        unmasked = dataclasses.replace(data, episode_starts=torch.zeros_like(data.episode_starts))
        assert (trainer.policy_log_probs(unmasked) - data.old_log_probs).abs().max() > 1e-3
    # Truncated episodes bootstrap from the critic's value of info["final_critic_obs"] (value norm not yet updated).
    for t, output in enumerate(env.outputs[-12:]):
        rows = torch.as_tensor(output.truncated).repeat_interleave(2)
        final = torch.as_tensor(output.info["final_critic_obs"]).reshape(8, -1)
        with torch.no_grad():
            torch.testing.assert_close(buf.final_values[t, rows], trainer.critic(final)[rows])
        assert torch.all(buf.final_values[t, ~rows] == 0)


def test_frozen_encoder_stays_bit_identical_while_the_rest_trains():
    env = MemoryEnv(num_envs=8, horizon=5)
    torch.manual_seed(0)
    actor = build_actor(env.obs_dim, env.priv_dim, env.act_dim)  # a stage-1 actor ...
    actor.replace_encoder(LSTMEncoder(env.obs_dim))  # ... with the stage-2 encoder swapped in
    config = MAPPOConfig(rollout_length=10, chunk_length=5, ppo_epochs=2, num_minibatches=2,
                         freeze_actor_encoder=True)
    trainer = MAPPOTrainer(env, actor, build_critic(env.obs_dim, env.priv_dim), config)
    encoder_ids = {id(p) for p in actor.encoder.parameters()}
    optimized_ids = {id(p) for group in trainer.actor_optimizer.param_groups for p in group["params"]}
    assert not encoder_ids & optimized_ids and all(not p.requires_grad for p in actor.encoder.parameters())
    encoder_before = {k: v.clone() for k, v in actor.encoder.state_dict().items()}
    rest_before = {k: v.detach().clone() for k, v in actor.named_parameters() if not k.startswith("encoder.")}
    critic_before = [p.detach().clone() for p in trainer.critic.parameters()]
    for _ in range(2):
        trainer.train_iteration()
    for key, value in actor.encoder.state_dict().items():
        assert torch.equal(value, encoder_before[key]), key
    for key, param in actor.named_parameters():
        if not key.startswith("encoder."):
            assert not torch.equal(param, rest_before[key]), key
    assert all(not torch.equal(a, b) for a, b in zip(trainer.critic.parameters(), critic_before))


def test_checkpoint_round_trip_with_weights_only_and_determinism():
    config = dataclasses.replace(FAST, rollout_length=8)
    a = _trainer(TargetEnv(num_envs=8), config)
    a.train_iteration()
    buffer = io.BytesIO()
    torch.save(a.state_dict(), buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)
    b = _trainer(TargetEnv(num_envs=8), config, init_seed=1)  # different initial weights, overwritten by the load
    b.load_state_dict(state)
    a.load_state_dict(state)  # both restart their environments from the same seed
    assert b.iteration == 1 and b.env_steps == 64
    stats_a, stats_b = a.train_iteration(), b.train_iteration()
    for key in ("mean_reward", "value_loss", "policy_loss", "approx_kl", "entropy"):
        assert stats_a[key] == stats_b[key], key
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters()):
        assert torch.equal(pa, pb)
    assert torch.equal(a.value_norm.mean, b.value_norm.mean) and b.value_norm.count.item() == 2 * 8 * 8 * 2


class _NaNObsEnv(TargetEnv):
    def step(self, actions):
        output = super().step(actions)
        output.obs[0, 1, 2] = np.nan
        return output


class _TruncatedNotDoneEnv(TargetEnv):
    def step(self, actions):
        output = super().step(actions)
        return dataclasses.replace(output, truncated=np.ones(self.num_envs, dtype=bool),
                                   done=np.zeros(self.num_envs, dtype=bool))


class _PerEnvPrivEnv(TargetEnv):
    """Returns p per environment, (N, priv_dim), as the environments did before p was per agent."""

    def _output(self, obs, **step_fields):
        return dataclasses.replace(super()._output(obs, **step_fields), priv=self.target.astype(np.float32))


class _PerAgentPrivEnv(TargetEnv):
    """The agents are given different p: p_0 = x, p_1 = -x."""

    def _priv(self):
        target = self.target.astype(np.float32)
        return np.stack([target, -target], axis=1)


def test_each_row_of_the_rollout_holds_its_own_agents_p():
    env = RecordingEnv(_PerAgentPrivEnv(num_envs=3))
    trainer = _trainer(env, dataclasses.replace(FAST, rollout_length=4))
    trainer.collect_rollout()
    for t, output in enumerate(env.outputs[:4]):
        np.testing.assert_array_equal(trainer.buffer.priv[t].numpy(), output.priv.reshape(6, -1))
    np.testing.assert_array_equal(trainer.buffer.critic_obs[..., 2 * env.obs_dim :], trainer.buffer.priv)
    assert not np.array_equal(env.outputs[0].priv[:, 0], env.outputs[0].priv[:, 1])


def test_bad_environment_output_and_configuration_raise():
    with pytest.raises(ValueError, match="obs contains NaN"):
        _trainer(_NaNObsEnv(num_envs=2), FAST).collect_rollout()
    with pytest.raises(ValueError, match=r"priv has shape \(2, 2\), expected \(2, 2, 2\)"):
        _trainer(_PerEnvPrivEnv(num_envs=2), FAST).collect_rollout()
    with pytest.raises(ValueError, match="truncated episode must also be done"):
        _trainer(_TruncatedNotDoneEnv(num_envs=2), FAST).collect_rollout()
    with pytest.raises(ValueError, match="chunk_length"):
        _trainer(MemoryEnv(num_envs=2), dataclasses.replace(FAST, chunk_length=5), recurrent=True)
    with pytest.raises(ValueError, match="clip_eps"):
        MAPPOConfig(clip_eps=0.0)
    with pytest.raises(ValueError, match="gamma"):
        MAPPOConfig(gamma=1.2)
    env = TargetEnv(num_envs=2)
    with pytest.raises(ValueError, match="critic input"):
        MAPPOTrainer(env, build_actor(3, 2, 2), build_critic(3, 4), FAST)


# ------------------------------------------------------------------------ the update's arithmetic, pinned

REFERENCE_PATH = Path(__file__).parent / "data" / "mappo_reference.npz"
REFERENCE_CASES = ("feedforward", "recurrent", "frozen_encoder")
REFERENCE_ITERATIONS = 3
REFERENCE_HIDDEN = 32  # the methods' layers at a quarter of their width keep the stored file small


def _reference_trainer(case: str) -> MAPPOTrainer:
    """A small trainer of each kind the methods build: feed-forward with PI, an LSTM actor, stage 3's frozen
    privileged-read-out LSTM; input and value normalization on, the KL-adaptive rate and a log-std floor."""
    config = dataclasses.replace(FAST, rollout_length=20, chunk_length=5, lr_schedule="kl_adaptive",
                                 min_log_std=-0.6, entropy_coef=0.0, seed=7,
                                 freeze_actor_encoder=case == "frozen_encoder")
    env = TargetEnv(num_envs=6) if case == "feedforward" else MemoryEnv(num_envs=6, horizon=7)
    torch.manual_seed(3)
    actor = build_actor(env.obs_dim, env.priv_dim, env.act_dim, uses_priv=case != "recurrent",
                        recurrent=case == "recurrent", init_log_std=-0.5, normalize_inputs=True,
                        hidden_size=REFERENCE_HIDDEN)
    if case == "frozen_encoder":
        actor.replace_encoder(PrivilegedLSTMEncoder.from_teacher(actor.encoder, REFERENCE_HIDDEN))
    critic = build_critic(env.obs_dim, env.priv_dim, normalize_inputs=True, hidden_size=REFERENCE_HIDDEN)
    return MAPPOTrainer(env, actor, critic, config)


def _reference_state(case: str) -> dict[str, np.ndarray]:
    """Every parameter and buffer of both networks, the value normalizer's statistics and the actor's learning
    rate after ``REFERENCE_ITERATIONS`` iterations of :func:`_reference_trainer`."""
    trainer = _reference_trainer(case)
    for _ in range(REFERENCE_ITERATIONS):
        trainer.train_iteration()
    state = {f"actor.{k}": v for k, v in trainer.actor.state_dict().items()}
    state.update({f"critic.{k}": v for k, v in trainer.critic.state_dict().items()})
    state.update({f"value_norm.{k}": v for k, v in trainer.value_norm.state_dict().items()})
    state["actor_lr"] = torch.tensor(trainer.actor_lr)
    return {f"{case}/{k}": v.detach().numpy() for k, v in state.items()}


def record_reference(path: Path = REFERENCE_PATH) -> None:
    """Store :func:`_reference_state` of every case (run once, with the implementation to be kept equal to:
    ``python -c "from tests.test_mappo import record_reference; record_reference()"``)."""
    with torch.random.fork_rng():
        torch.set_num_threads(1)
        np.savez_compressed(path, **{k: v for case in REFERENCE_CASES for k, v in _reference_state(case).items()})


@pytest.mark.parametrize("case", REFERENCE_CASES)
def test_training_arithmetic_equals_the_recorded_reference(case):
    """Three iterations end where the implementation recorded in tests/data/mappo_reference.npz ended: the
    speed-ups of the update (learning/ppo/mappo.py, "Cost") change how it is computed, not what it learns."""
    recorded = np.load(REFERENCE_PATH)
    state = _reference_state(case)
    assert set(state) == {k for k in recorded.files if k.startswith(f"{case}/")}
    for key, value in state.items():
        np.testing.assert_allclose(value, recorded[key], rtol=1e-5, atol=1e-6, err_msg=key)
